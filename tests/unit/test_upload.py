"""Uploaded tasks (cc_viz.upload): a good upload is validated like --task; each kind of stranger's
file is refused with a line naming the file and the problem, and a refusal leaves nothing behind."""

import pathlib
import zipfile

import pytest

from cc_viz import generate, scene, upload
from cc_viz.upload import UploadError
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
    files = upload.unpack("mine.zip", _zip({"generated_3.toml": GEN_TOML, XML_NAME: GEN_XML, "folder/": b""}))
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
        upload.unpack(name, b"x = 1")
    assert says in str(info.value) and repr(name) in str(info.value) or says in str(info.value) and name in str(info.value)


def test_a_file_over_the_size_limit_is_refused_and_the_limit_is_stated():
    with pytest.raises(UploadError, match=r"big.toml: 1,000,001 bytes; an uploaded toml file may be at most 1 MB"):
        upload.unpack("big.toml", b"#" * (upload.MAX_FILE_BYTES + 1))
    assert upload.unpack("ok.toml", b"#" * upload.MAX_FILE_BYTES) == {"ok.toml": b"#" * upload.MAX_FILE_BYTES}


def test_an_empty_file_is_refused():
    with pytest.raises(UploadError, match="empty.xml: the file is empty"):
        upload.unpack("empty.xml", b"")


def test_a_zip_member_larger_than_a_file_may_be_is_refused_before_it_is_read():
    bomb = _zip({"big.toml": b"0" * (upload.MAX_FILE_BYTES + 10)})  # compresses to a few kB
    assert len(bomb) < 20_000
    with pytest.raises(UploadError, match=r"'big.toml': 1,000,010 bytes unpacked; a file may be at most 1 MB"):
        upload.unpack("bomb.zip", bomb)


@pytest.mark.parametrize("member, says", [("sub/task.toml", "no folders"), ("../task.toml", "no folders"),
                                          ("/abs/task.toml", "absolute"), ("inner.zip", "a zip inside the zip"),
                                          ("notes.txt", "only .toml")])
def test_zip_members_with_paths_or_other_kinds_are_refused(member, says):
    with pytest.raises(UploadError) as info:
        upload.unpack("both.zip", _zip({member: b"x"}))
    assert says in str(info.value) and "both.zip" in str(info.value)


def test_a_file_that_is_not_a_zip_is_refused():
    with pytest.raises(UploadError, match="bad.zip: not a valid zip file"):
        upload.unpack("bad.zip", b"PK\x03\x04 not really")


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
    ("\xff\xfe".encode("latin-1").decode("latin-1"), "not UTF-8 text"),
])
def test_bad_xml_is_refused(tmp_path, xml, says):
    content = xml.encode("latin-1") if "\xff" in xml else xml.encode()
    problems = _refused({"generated_3.toml": GEN_TOML, XML_NAME: content}, tmp_path)
    assert len(problems) == 1 and problems[0].startswith(XML_NAME) and says in problems[0], problems


def test_elements_beyond_a_static_world_are_refused(tmp_path):
    xml = _xml_with('<actuator><motor joint="j"/></actuator>').replace(
        b'<frame name="robot_base"', b'<body name="b"><joint name="j"/><geom size=".1"/></body><frame name="robot_base"')
    problems = _refused({"generated_3.toml": GEN_TOML, XML_NAME: xml}, tmp_path)
    assert any("element(s) ['actuator', 'body', 'joint', 'motor'] are not allowed" in p for p in problems), problems


def test_too_many_geoms_are_refused(tmp_path):
    geoms = "".join(f'<geom name="g{i}" type="sphere" size="0.01" pos="2 2 {i}"/>' for i in range(upload.MAX_GEOMS))
    xml = GEN.mjcf.replace("</worldbody>", geoms + "</worldbody>").encode()
    problems = _refused({"generated_3.toml": GEN_TOML, XML_NAME: xml}, tmp_path)
    assert any(f"geoms; an uploaded environment may have at most {upload.MAX_GEOMS}" in p for p in problems), problems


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
    assert (upload.MAX_FILE_BYTES, upload.MAX_ZIP_BYTES) == (1_000_000, 2_000_000)
    assert upload.builtin_scenes() == sorted(p.name for p in scene.SCENES_DIR.glob("*.xml"))
    assert "table.xml" in upload.builtin_scenes()
