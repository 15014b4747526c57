"""Uploaded tasks (cc_viz.task.upload): a good upload is validated like --task; each kind of stranger's
file is refused with a line naming the file and the problem, and a refusal leaves nothing behind."""

import io
import pathlib
import zipfile

import pytest

from cc_viz.model import scene
from cc_viz.task import generate, mjcf_check, unpack, upload
from cc_viz.task.unpack import UploadError
from uploads import zip_bytes  # tests/uploads.py (tests/ is on sys.path: conftest)

ZIGZAG = (scene.SCENES_DIR / "zigzag.toml").read_text()
GEN = generate.generate(3)        # a table, walls and stops: a task with its own environment file
GEN_TOML, GEN_XML = GEN.toml.encode(), GEN.mjcf.encode()
XML_NAME = "generated_3.xml"


def _zip(members: dict[str, bytes]) -> bytes:
    return zip_bytes(members, zipfile.ZIP_DEFLATED)   # deflated: a bomb is small on the wire


def _refused(files: dict[str, bytes], root: pathlib.Path) -> list[str]:
    with pytest.raises(UploadError) as info:
        upload.accept(files, root)
    assert not root.exists() or list(root.iterdir()) == [], "a refused upload left files behind"
    return info.value.problems


def _xml_with(extra: str) -> bytes:
    return GEN.mjcf.replace("<worldbody>", extra + "\n  <worldbody>", 1).encode()


# ----------------------------------------------------------------------------- accepted
def test_a_task_and_its_environment_are_validated_and_kept_under_the_root(tmp_path):
    a = upload.accept({"generated_3.toml": GEN_TOML, XML_NAME: GEN_XML}, tmp_path / "uploads")
    assert a.directory.parent == tmp_path / "uploads"
    assert a.task.name == "generated_3"
    assert a.task.environment_path == (a.directory / XML_NAME).resolve()
    assert (a.directory / XML_NAME).read_bytes() == GEN_XML
    assert a.toml_path.read_bytes() == GEN_TOML
    assert a.task.contact_names == GEN.task.contact_names
    assert a.task.segments == GEN.task.segments


def test_a_zip_of_both_is_the_same_upload(tmp_path):
    files = unpack.unpack("mine.zip", _zip({"generated_3.toml": GEN_TOML, XML_NAME: GEN_XML, "folder/": b""}))
    assert files == {"generated_3.toml": GEN_TOML, XML_NAME: GEN_XML}
    assert upload.accept(files, tmp_path).task.contacts == GEN.task.contacts


def test_a_task_naming_a_builtin_scene_needs_no_xml_and_never_reads_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "table.xml").write_text("<mujoco><worldbody/></mujoco>")  # a local file of the same name
    a = upload.accept({"mine.toml": ZIGZAG.encode()}, tmp_path / "uploads")
    assert a.task.environment_path == (scene.SCENES_DIR / "table.xml").resolve()


def test_two_uploads_of_one_task_get_two_directories(tmp_path):
    a = upload.accept({"mine.toml": ZIGZAG.encode()}, tmp_path)
    b = upload.accept({"mine.toml": ZIGZAG.encode()}, tmp_path)
    assert a.directory != b.directory and a.toml_path.is_file() and b.toml_path.is_file()


# ----------------------------------------------------------------------------- names and sizes
@pytest.mark.parametrize("name, says", [
    ("../evil.toml", "no folders, '../' or absolute paths"),
    ("/etc/evil.toml", "no folders, '../' or absolute paths"),
    ("sub/evil.toml", "no folders"),
    ("..\\evil.toml", "no folders"),
    (".hidden.toml", "plain file name"),
    ("C:evil.toml", "plain file name"),
    ("evil.py", "only .toml (the task), .xml (its environment) or .zip"),
    ("a b.toml", "letters, digits"),
])
def test_file_names_that_could_escape_or_are_not_task_files_are_refused(name, says):
    with pytest.raises(UploadError) as info:
        unpack.unpack(name, b"x = 1")
    assert says in str(info.value) and repr(name) in str(info.value) or says in str(info.value) and name in str(info.value)


def test_a_file_over_the_size_limit_is_refused_and_the_limit_is_stated():
    with pytest.raises(UploadError, match=r"big.toml: 1,000,001 bytes; an uploaded toml file may be at most 1 MB"):
        unpack.unpack("big.toml", b"#" * (unpack.MAX_FILE_BYTES + 1))
    assert unpack.unpack("ok.toml", b"#" * unpack.MAX_FILE_BYTES) == {"ok.toml": b"#" * unpack.MAX_FILE_BYTES}


def test_an_empty_file_is_refused():
    with pytest.raises(UploadError, match="empty.xml: the file is empty"):
        unpack.unpack("empty.xml", b"")


def test_a_zip_member_larger_than_a_file_may_be_is_refused_before_it_is_read():
    bomb = _zip({"big.toml": b"0" * (unpack.MAX_FILE_BYTES + 10)})  # compresses to a few kB
    assert len(bomb) < 20_000
    with pytest.raises(UploadError, match=r"'big.toml': 1,000,010 bytes unpacked; a file may be at most 1 MB"):
        unpack.unpack("bomb.zip", bomb)


@pytest.mark.parametrize("member, says", [("sub/task.toml", "no folders"), ("../task.toml", "no folders"),
                                          ("/abs/task.toml", "absolute"), ("inner.zip", "a zip inside the zip"),
                                          ("notes.txt", "only .toml")])
def test_zip_members_with_paths_or_other_kinds_are_refused(member, says):
    with pytest.raises(UploadError) as info:
        unpack.unpack("both.zip", _zip({member: b"x"}))
    assert says in str(info.value) and "both.zip" in str(info.value)


def test_a_file_that_is_not_a_zip_is_refused():
    with pytest.raises(UploadError, match="bad.zip: not a valid zip file"):
        unpack.unpack("bad.zip", b"PK\x03\x04 not really")


# ----------------------------------------------------------------------------- the environment reference
@pytest.mark.parametrize("env, says", [
    ("../secret.xml", "no folders, '../' or absolute paths"),
    ("/etc/secret.xml", "no folders, '../' or absolute paths"),
    ("scenes/table.xml", "no folders"),
    ("table.toml", "name the .xml file"),
    ("elsewhere.xml", "'elsewhere.xml' is neither in the upload nor a built-in scene"),
])
def test_an_environment_outside_the_upload_is_refused(tmp_path, env, says):
    toml = GEN.toml.replace(f'environment = "{XML_NAME}"', f'environment = "{env}"').encode()
    assert toml != GEN_TOML
    problems = _refused({"generated_3.toml": toml}, tmp_path)
    assert any(p.startswith("generated_3.toml: environment:") and says in p for p in problems), problems


def test_an_xml_the_task_does_not_name_is_refused(tmp_path):
    problems = _refused({"mine.toml": ZIGZAG.encode(), "other.xml": GEN_XML}, tmp_path)
    assert problems == ["other.xml: not the environment mine.toml names ('table.xml')"]


def test_two_tasks_in_one_upload_are_refused(tmp_path):
    problems = _refused({"a.toml": ZIGZAG.encode(), "b.toml": ZIGZAG.encode()}, tmp_path)
    assert "one task TOML and at most one environment XML" in problems[0]


# ----------------------------------------------------------------------------- the MJCF file
@pytest.mark.parametrize("extra, says", [
    ('<include file="../../../etc/passwd"/>', '<include file="../../../etc/passwd"> is refused'),
    ('<include file="other.xml"/>', "an upload is one environment file"),
    ('<asset><mesh name="m" file="/usr/share/mesh.stl"/></asset>', '<mesh file="/usr/share/mesh.stl">: file references are refused'),
    ('<compiler meshdir="/home"/>', '<compiler meshdir="/home">: file references are refused'),
    ('<asset><texture name="t" type="skybox" fileright="../x.png"/></asset>', 'fileright="../x.png"'),
])
def test_includes_and_file_references_in_the_environment_are_refused(tmp_path, extra, says):
    problems = _refused({"generated_3.toml": GEN_TOML, XML_NAME: _xml_with(extra)}, tmp_path)
    assert any(p.startswith(f"{XML_NAME}: ") and says in p for p in problems), problems


def test_a_doctype_or_entity_is_refused_before_parsing(tmp_path):
    lol = ('<?xml version="1.0"?>\n<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;">]>\n'
           '<mujoco><worldbody><geom name="table" type="box" size="1 1 1"/></worldbody></mujoco>')
    problems = _refused({"generated_3.toml": GEN_TOML, XML_NAME: lol.encode()}, tmp_path)
    assert problems == [f"{XML_NAME}: a DOCTYPE or ENTITY declaration is refused (MJCF needs neither)"]


@pytest.mark.parametrize("xml, says", [
    ("<mujoco><worldbody>", "not well-formed XML"),
    ("<robot name='x'/>", "the root element must be <mujoco>, got <robot>"),
    ("\xff\xfe", "UTF-16 or UTF-32 text"),             # a UTF-16 byte order mark
    ("<mujoco>caf\xe9</mujoco>", "not UTF-8 text"),     # latin-1
])
def test_bad_xml_is_refused(tmp_path, xml, says):
    content = xml.encode("latin-1") if any(c in xml for c in "\xff\xe9") else xml.encode()
    problems = _refused({"generated_3.toml": GEN_TOML, XML_NAME: content}, tmp_path)
    assert len(problems) == 1 and problems[0].startswith(XML_NAME) and says in problems[0], problems


def test_elements_beyond_a_static_world_are_refused(tmp_path):
    xml = _xml_with('<actuator><motor joint="j"/></actuator>').replace(
        b'<frame name="robot_base"', b'<body name="b"><joint name="j"/><geom size=".1"/></body><frame name="robot_base"')
    problems = _refused({"generated_3.toml": GEN_TOML, XML_NAME: xml}, tmp_path)
    assert any("element(s) ['actuator', 'body', 'joint', 'motor'] are not allowed" in p for p in problems), problems


def test_too_many_geoms_are_refused(tmp_path):
    geoms = "".join(f'<geom name="g{i}" type="sphere" size="0.01" pos="2 2 {i}"/>' for i in range(mjcf_check.MAX_GEOMS))
    xml = GEN.mjcf.replace("</worldbody>", geoms + "</worldbody>").encode()
    problems = _refused({"generated_3.toml": GEN_TOML, XML_NAME: xml}, tmp_path)
    assert any(f"geoms; an uploaded environment may have at most {mjcf_check.MAX_GEOMS}" in p for p in problems), problems


def test_an_environment_that_does_not_compile_with_the_robot_is_refused(tmp_path):
    xml = GEN.mjcf.replace('<geom name="table"', '<geom name="robot/x" type="sphere" size="0.01" pos="2 2 2"/>'
                           '<geom name="table"').encode()
    problems = _refused({"generated_3.toml": GEN_TOML, XML_NAME: xml}, tmp_path)
    assert len(problems) == 1 and "reserved for the robot" in problems[0] and str(tmp_path) not in problems[0]


def test_a_surface_missing_from_the_environment_is_refused_as_by_the_task_checks(tmp_path):
    xml = GEN.mjcf.replace('name="wall"', 'name="fence"').encode()
    problems = _refused({"generated_3.toml": GEN_TOML, XML_NAME: xml}, tmp_path)
    assert any(p.startswith("generated_3.toml: contact[1].surface: no geom \"wall\" in the environment file")
               for p in problems), problems


def test_an_environment_without_a_table_is_refused(tmp_path):
    xml = GEN.mjcf.replace('name="table"', 'name="bench"').encode()
    problems = _refused({"generated_3.toml": GEN_TOML, XML_NAME: xml}, tmp_path)
    assert problems == [f"{XML_NAME}: missing required geom(s) ['table']; the file has "
                        "['bench', 'floor', 'platform', 'stop', 'wall']"]


# ----------------------------------------------------------------------------- the task file
def test_a_bad_task_field_is_refused_with_the_task_checks_line(tmp_path):
    toml = ZIGZAG.replace("confidence = 0.95", "confidence = 1.5").encode()
    problems = _refused({"mine.toml": toml}, tmp_path)
    assert problems == ["mine.toml: controller.confidence: must be a finite number strictly between 0 and 1, got 1.5"]


def test_a_target_force_over_the_ceiling_is_refused(tmp_path):
    toml = ZIGZAG.replace("target_force_n = 8.0", "target_force_n = 80.0")
    assert toml != ZIGZAG
    problems = _refused({"mine.toml": toml.encode()}, tmp_path)
    assert problems == ["mine.toml: contact[0].target_force_n: must be a finite number > 0 and at most 50 [N], got 80.0"]


def test_text_that_is_not_toml_is_refused(tmp_path):
    problems = _refused({"mine.toml": b"name = [unclosed"}, tmp_path)
    assert len(problems) == 1 and problems[0].startswith("mine.toml: not valid TOML:")


def test_too_many_segments_are_refused_before_any_is_solved(tmp_path):
    segs = '\n[[segment]]\nposition_m = [0.45, 0.0, 0.2]\nduration_s = 1.0\n' * (upload.MAX_ITEMS["segment"] + 1)
    problems = _refused({"mine.toml": (ZIGZAG + segs).encode()}, tmp_path)
    assert any("segment: at most 100 [[segment]] tables in an upload, got" in p for p in problems), problems


# ----------------------------------------------------------------------------- one file after the other
def test_pending_holds_the_toml_until_its_environment_comes():
    p = upload.Pending()
    files, msg = p.add("generated_3.toml", GEN_TOML)
    assert files is None and msg == ("generated_3.toml is held: now upload generated_3.xml, the environment it "
                                     "names (or one .zip with both)")
    files, msg = p.add(XML_NAME, GEN_XML)
    assert files == {"generated_3.toml": GEN_TOML, XML_NAME: GEN_XML} and msg == ""
    assert p.files == {}


def test_pending_holds_the_xml_until_the_toml_comes_and_a_newer_xml_replaces_it():
    p = upload.Pending()
    assert p.add("old.xml", b"<mujoco/>")[0] is None
    files, msg = p.add(XML_NAME, GEN_XML)
    assert files is None and "now upload the task TOML" in msg and set(p.files) == {XML_NAME}
    files, _ = p.add("generated_3.toml", GEN_TOML)
    assert files == {"generated_3.toml": GEN_TOML, XML_NAME: GEN_XML}


def test_pending_passes_a_builtin_scene_task_alone_and_a_refused_file_clears_it():
    p = upload.Pending()
    p.add("x.xml", b"<mujoco/>")
    assert p.add("mine.toml", ZIGZAG.encode()) == ({"mine.toml": ZIGZAG.encode()}, "")
    p.add("x.xml", b"<mujoco/>")
    with pytest.raises(UploadError):
        p.add("../x.toml", b"")
    assert p.files == {}


def test_pending_hands_a_toml_with_an_unusable_environment_on_to_be_refused(tmp_path):
    toml = ZIGZAG.replace('environment = "table.xml"', 'environment = "../../etc/passwd.xml"').encode()
    files, msg = upload.Pending().add("mine.toml", toml)
    assert files == {"mine.toml": toml} and msg == ""
    assert "'../../etc/passwd.xml' is refused" in _refused(files, tmp_path)[0]


def test_the_limits_are_the_documented_ones():
    assert (unpack.MAX_FILE_BYTES, unpack.MAX_ZIP_BYTES) == (1_000_000, 2_000_000)
    assert upload.builtin_scenes() == sorted(p.name for p in scene.SCENES_DIR.glob("*.xml"))
    assert "table.xml" in upload.builtin_scenes()


# ----------------------------------------------------------------------------- issue 30: what an attacker tried
def _never(what):
    def fail(*a, **k):
        raise AssertionError(f"{what} was called")
    return fail


def _one_member_zip(name: str, data: bytes, compression: int) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        info = zipfile.ZipInfo(name)
        info.compress_type = compression
        zf.writestr(info, data)
    return buf.getvalue()


@pytest.mark.parametrize("method, number", [(zipfile.ZIP_BZIP2, 12), (zipfile.ZIP_LZMA, 14)])
def test_a_bz2_or_lzma_zip_is_refused_before_any_member_is_inflated(monkeypatch, method, number):
    bomb = _one_member_zip("t.toml", b"\0" * 3_000_000, method)
    assert len(bomb) < 10_000                              # small on the wire, 3 MB (or 1 GB) inflated
    monkeypatch.setattr(zipfile.ZipFile, "open", _never("ZipFile.open"))
    with pytest.raises(UploadError) as info:
        unpack.unpack("bomb.zip", bomb)
    assert info.value.problems == [f"bomb.zip: compression method(s) [{number}] refused; an uploaded zip's members "
                                   "must be stored or deflated (a plain zip)"]


def test_a_zip_of_many_members_is_refused_before_any_is_read(monkeypatch):
    many = _zip({f"m{i}.xml": b"<mujoco/>" for i in range(1840)})
    monkeypatch.setattr(zipfile.ZipFile, "open", _never("ZipFile.open"))
    with pytest.raises(UploadError) as info:
        unpack.unpack("many.zip", many)
    assert info.value.problems == ["many.zip: 1,840 members; an uploaded zip holds the task TOML and at most one "
                                   f"environment XML (at most {unpack.MAX_MEMBERS} members)"]


def test_the_members_of_a_zip_are_bounded_in_all_and_reading_stops_there(monkeypatch):
    reads = []
    real = zipfile.ZipExtFile.read
    monkeypatch.setattr(zipfile.ZipExtFile, "read", lambda self, n=-1: reads.append(n) or real(self, n))
    three = _zip({"a.toml": b"#" * 900_000, "b.xml": b"#" * 900_000, "c.xml": b"#" * 900_000})
    with pytest.raises(UploadError) as info:
        unpack.unpack("three.zip", three)
    assert info.value.problems == ["three.zip: 'c.xml': inflates to more than 1 MB (a file's limit), or the zip to "
                                   "more than 2 MB in all"]
    assert reads and all(0 < n <= 65536 for n in reads)    # in chunks, never "all of it"
    assert sum(reads) <= unpack.MAX_UNZIPPED_BYTES + 4 * 65536  # the budget, and a chunk or so a member more


def test_many_flat_frames_are_refused_before_any_tree_or_spec_is_built(tmp_path, monkeypatch):
    import mujoco

    monkeypatch.setattr(mujoco.MjSpec, "from_string", _never("MjSpec.from_string"))
    monkeypatch.setattr(mujoco.MjSpec, "from_file", _never("MjSpec.from_file"))
    frames = GEN.mjcf.replace("<worldbody>", "<worldbody>" + "<frame/>" * 120_000, 1).encode()
    assert len(frames) < unpack.MAX_FILE_BYTES
    assert _refused({"generated_3.toml": GEN_TOML, XML_NAME: frames}, tmp_path) == [
        f"{XML_NAME}: more than 1000 elements; an uploaded environment may have at most 1000"]
    deep = _xml_with("<default>" * 20 + "</default>" * 20)
    assert _refused({"generated_3.toml": GEN_TOML, XML_NAME: deep}, tmp_path) == [
        f"{XML_NAME}: elements nested more than 16 deep are refused"]


DEEP_TOML = {
    "header 100,000 deep": ("[" + ".".join(["a"] * 100_000) + "]\n", "nested more than 16 deep"),
    "inline arrays 300,000 deep": ("x = " + "[" * 300_000, "nested more than 16 deep"),
    "inline tables 50,000 deep": ("x = " + "{a = " * 50_000, "nested more than 16 deep"),
    "a 500,000-digit integer": ("x = " + "1" * 500_000, "a value of 500,000 characters; a number may have at most 100"),
}


@pytest.mark.parametrize("case", list(DEEP_TOML))
def test_deep_or_huge_toml_is_refused_before_tomllib_sees_it(tmp_path, monkeypatch, case):
    import tomllib

    text, says = DEEP_TOML[case]
    monkeypatch.setattr(tomllib, "loads", _never("tomllib.loads"))
    problems = _refused({"mine.toml": (ZIGZAG + "\n" + text).encode()}, tmp_path)
    assert len(problems) == 1 and problems[0].startswith("mine.toml: line ") and says in problems[0], problems
    assert upload.environment_of((ZIGZAG + "\n" + text).encode()) is None  # nor when a page holds it


@pytest.mark.parametrize("case", ["inline arrays 300,000 deep", "a 500,000-digit integer"])
def test_what_tomllib_raises_beyond_the_scan_is_a_refusal_naming_the_file(tmp_path, monkeypatch, case):
    from cc_viz.task import toml_limits

    monkeypatch.setattr(toml_limits, "scan", lambda text: None)  # as if the scan missed it
    problems = _refused({"mine.toml": (ZIGZAG + "\n" + DEEP_TOML[case][0]).encode()}, tmp_path)
    assert len(problems) == 1 and problems[0].startswith("mine.toml: not valid TOML: "), problems


@pytest.mark.parametrize("encoding", ["utf-16-le", "utf-16-be", "utf-16", "utf-32-le", "utf-32"])
def test_a_doctype_in_utf16_or_utf32_is_refused_before_any_parse(tmp_path, encoding):
    lol = '<!DOCTYPE m [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;">]><mujoco><worldbody>&b;</worldbody></mujoco>'
    problems = _refused({"generated_3.toml": GEN_TOML, XML_NAME: lol.encode(encoding)}, tmp_path)
    assert problems == [f"{XML_NAME}: UTF-16 or UTF-32 text (a byte order mark or NUL bytes) is refused; save the "
                        "file as UTF-8"]
    assert _refused({"mine.toml": ZIGZAG.encode(encoding)}, tmp_path) == [
        "mine.toml: UTF-16 or UTF-32 text (a byte order mark or NUL bytes) is refused; save the file as UTF-8"]


def test_a_utf8_byte_order_mark_is_read_as_utf8(tmp_path):
    assert upload.accept({"mine.toml": b"\xef\xbb\xbf" + ZIGZAG.encode()}, tmp_path).task.name == "zigzag"


@pytest.mark.parametrize("attr, value, range_", [
    ("rgba", "nan 0.5 0.5 1", "[0, 1]"), ("rgba", "0.5 0.5 0.5 2", "[0, 1]"), ("pos", "1e999 0 0", "[-10, 10]"),
    ("size", "0x1p5 0.1 0.1", "[0, 10]"), ("friction", "-1 0.005 0.0001", "[0, 10]"), ("size", "1e30 1 1", "[0, 10]"),
    ("solref", "inf 1", "[-10000, 10000]"), ("quat", "1 0 0 NaN", "[-10000, 10000]"),
])
def test_every_number_of_the_world_is_finite_and_in_range(tmp_path, monkeypatch, attr, value, range_):
    monkeypatch.chdir(tmp_path)
    xml = _xml_with(f'<worldbody><geom name="evil" type="box" size="0.1 0.1 0.1" {attr}="{value}"/></worldbody>')
    if attr == "size":
        xml = _xml_with(f'<worldbody><geom name="evil" type="box" size="{value}"/></worldbody>')
    problems = _refused({"generated_3.toml": GEN_TOML, XML_NAME: xml}, tmp_path / "uploads")
    assert problems == [f'{XML_NAME}: <geom name="evil"> {attr}="{value}": must be finite decimal numbers in {range_}']
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()  # MuJoCo never saw it (and logs elsewhere if it had)


@pytest.mark.parametrize("edit, says", [
    (("process_std_m = 0.002", "process_std_m = 1e200"), "contact[0].process_std_m: must be a finite number >= 0 "
                                                         "and at most 1 [m], got 1e+200"),
    (('name = "zigzag"', 'name = "/abs/path"'), 'name: must be at most 64 characters'),
    (('name = "zigzag"', 'name = "../../../../x"'), 'got "../../../../x"'),
    (('name = "table"', 'name = "a/b/../../x"'), 'contact[0].name: must be at most 64 characters'),
])
def test_huge_numbers_and_path_names_in_an_uploaded_task_are_refused(tmp_path, edit, says):
    assert edit[0] in ZIGZAG
    problems = _refused({"mine.toml": ZIGZAG.replace(*edit, 1).encode()}, tmp_path)
    assert len(problems) == 1 and problems[0].startswith("mine.toml: ") and says in problems[0], problems


def test_an_upload_the_session_refuses_to_add_leaves_no_directory(tmp_path):
    from cc_viz.app.commands import Refused

    def full(task, path):
        assert path.is_file()  # accepted and written...
        raise Refused("this session already offers 50 uploaded tasks")
    for _ in range(3):
        with pytest.raises(Refused):
            upload.accept_and_add({"mine.toml": ZIGZAG.encode()}, tmp_path, full)
    assert list(tmp_path.iterdir()) == []  # ...and removed again: refusals never fill the disk
    label = upload.accept_and_add({"mine.toml": ZIGZAG.encode()}, tmp_path, lambda task, path: f"upload: {task.name}")
    assert label == "upload: zigzag" and len(list(tmp_path.iterdir())) == 1


def test_the_upload_lock_is_never_held_while_a_file_is_parsed(tmp_path, monkeypatch):
    import threading

    from cc_viz.task import toml_limits
    from cc_viz.viz.upload_panel import UploadPanel

    panel = object.__new__(UploadPanel)  # no GUI: only the receiving half
    session = type("Session", (), {"upload_dir": tmp_path, "add_task": lambda self, task, path: "upload: x"})()
    panel.session, panel._pending, panel._lock = session, {}, threading.Lock()
    parsed = []
    real_read, real_tree = toml_limits.read, mjcf_check._bounded_tree
    monkeypatch.setattr(toml_limits, "read", lambda text: parsed.append(panel._lock.locked()) or real_read(text))
    monkeypatch.setattr(mjcf_check, "_bounded_tree", lambda *a: parsed.append(panel._lock.locked()) or real_tree(*a))
    notes = []
    client = type("Client", (), {"client_id": 1, "add_notification": lambda self, t, b, **k: notes.append((t, b))})()
    panel.receive(client, "generated_3.toml", GEN_TOML)                 # held: its environment is still to come
    assert notes[-1][0] == "Upload held" and parsed == [False]
    panel.receive(client, "deep.toml", b"x = " + b"[" * 300_000)      # refused, the held one replaced
    assert notes[-1] == ("Upload refused: deep.toml", "deep.toml: line 1: tables, dotted keys and arrays nested more "
                                                      "than 16 deep")
    assert panel.receive(client, XML_NAME, GEN_XML) is None and notes[-1][0] == "Upload held"
    assert panel.receive(client, "generated_3.toml", GEN_TOML) == "upload: x"   # complete: accepted and added
    assert len(parsed) >= 5 and not any(parsed)                        # every parse ran with the lock free
