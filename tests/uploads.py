"""Upload test material shared by the unit, app and browser tests (not a test module)."""

import io
import zipfile


def zip_bytes(members: dict[str, bytes], compression: int = zipfile.ZIP_STORED) -> bytes:
    """A zip archive (as an upload's bytes) holding ``members`` (name -> content)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


# ----------------------------------------------------------------------------- issue 30's attacks
BOMB_BYTES = 128 * 2**20   # what a bomb inflates to: more than the +100 MB the app may grow by while checking it


def streamed_member_zip(name: str, method: int, total: int, *, claim: int | None = None) -> bytes:
    """A one-member zip whose member is ``total`` zero bytes compressed with ``method`` (streamed:
    never ``total`` bytes in memory); with ``claim`` its headers lie that it unpacks to that many."""
    buf, chunk = io.BytesIO(), b"\0" * 2**20
    with zipfile.ZipFile(buf, "w") as zf:
        info = zipfile.ZipInfo(name)
        info.compress_type = method
        with zf.open(info, "w") as f:
            for _ in range(total // len(chunk)):
                f.write(chunk)
    return buf.getvalue() if claim is None else lie(buf.getvalue(), claim)


def lie(one_member_zip: bytes, claim: int) -> bytes:
    """The zip with its member's uncompressed size (local header and central directory) set to ``claim``."""
    import struct

    data = bytearray(one_member_zip)
    assert data[:4] == b"PK\x03\x04" and data.count(b"PK\x01\x02") == 1
    struct.pack_into("<I", data, 22, claim)
    struct.pack_into("<I", data, data.rindex(b"PK\x01\x02") + 24, claim)
    return bytes(data)


def repeated_member_zip(n: int, data: bytes, prefix: str = "m", suffix: str = ".xml") -> bytes:
    """A zip of ``n`` deflated members each holding ``data``, compressed once (building it with
    zipfile would deflate ``data`` ``n`` times): issue 30's 1.99 MB zip of 1,840 1 MB members."""
    import struct
    import zlib

    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    packed, crc = c.compress(data) + c.flush(), zlib.crc32(data)
    out, central = io.BytesIO(), io.BytesIO()
    for i in range(n):
        name, offset = f"{prefix}{i}{suffix}".encode(), out.tell()
        sizes = (crc, len(packed), len(data), len(name))
        out.write(struct.pack("<4s5H3I2H", b"PK\x03\x04", 20, 0, 8, 0, 0x21, *sizes, 0) + name + packed)
        central.write(struct.pack("<4s6H3I5H2I", b"PK\x01\x02", 20, 20, 0, 8, 0, 0x21, *sizes, 0, 0, 0, 0, 0, offset)
                      + name)
    start = out.tell()
    out.write(central.getvalue())
    out.write(struct.pack("<4s4H2IH", b"PK\x05\x06", 0, 0, n, n, len(central.getvalue()), start, 0))
    return out.getvalue()


def attacks(zigzag: str, gen_toml: str, gen_xml: str) -> list[tuple[str, str, bytes]]:
    """The uploads issue 30 tried as an attacker (label, file name, bytes), each of which the app
    must refuse: ``zigzag`` a task naming a built-in scene, ``gen_toml``/``gen_xml`` a task and
    the environment it names (``generated_3.xml``)."""
    env = "generated_3.xml"

    def with_env(xml: str) -> bytes:
        return zip_bytes({"generated_3.toml": gen_toml.encode(), env: xml.encode()}, zipfile.ZIP_DEFLATED)

    def world(extra: str) -> bytes:
        return with_env(gen_xml.replace("<worldbody>", "<worldbody>" + extra, 1))

    def head(extra: str) -> bytes:
        return with_env(gen_xml.replace("<worldbody>", extra + "<worldbody>", 1))

    deflated = streamed_member_zip("t.toml", zipfile.ZIP_DEFLATED, BOMB_BYTES)
    lol = '<!DOCTYPE m [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]>'
    return [
        # 1. bz2 / LZMA members: no output bound when inflated
        ("bz2 bomb", "bz2.zip", streamed_member_zip("t.toml", zipfile.ZIP_BZIP2, BOMB_BYTES, claim=1000)),
        ("lzma bomb", "lzma.zip", streamed_member_zip("t.toml", zipfile.ZIP_LZMA, BOMB_BYTES, claim=1000)),
        ("honest deflate bomb", "deflate.zip", deflated),
        ("lying deflate bomb", "lying.zip", lie(deflated, 1000)),
        # 2. many members
        ("1,840 deflated 1 MB members", "many.zip",
         repeated_member_zip(1840, b"\0" * 1_000_000)),
        ("3,000 bz2 members", "many_bz2.zip",
         zip_bytes({f"m{i}.toml": b"\0" * 65536 for i in range(3000)}, zipfile.ZIP_BZIP2)),
        ("three members over the zip's budget", "three.zip",
         zip_bytes({"a.toml": b"#" * 900_000, "b.xml": b"#" * 900_000, "c.xml": b"#" * 900_000}, zipfile.ZIP_DEFLATED)),
        # 3. elements: adding them to a spec grows with their square
        ("120,000 flat frames", "frames.zip", world("<frame/>" * 120_000)),
        ("10,000 geoms", "geoms.zip", world("".join(f'<geom type="sphere" size="0.01" pos="2 2 {i % 9}"/>'
                                                    for i in range(10_000)))),
        ("elements 5,000 deep", "deep.zip", world("<frame>" * 5000 + "</frame>" * 5000)),
        # 4. and 9. TOML nesting and number size
        ("TOML header 100,000 deep", "header.toml", (zigzag + "\n[" + ".".join(["a"] * 100_000) + "]\n").encode()),
        ("inline arrays 300,000 deep", "arrays.toml", (zigzag + "\nx = " + "[" * 300_000).encode()),
        ("inline tables 50,000 deep", "tables.toml", (zigzag + "\nx = " + "{a = " * 50_000).encode()),
        ("a 500,000-digit integer", "digits.toml", (zigzag + "\nx = " + "1" * 500_000).encode()),
        # 6., 7. numbers of the world
        ("an XML with nan", "nan.zip", world('<geom name="evil" type="box" size="nan 0.1 0.1"/>')),
        ("rgba nan", "rgba.zip", world('<geom name="evil" type="box" size="0.1 0.1 0.1" rgba="nan 0.5 0.5 1"/>')),
        # 8. entities hidden by the encoding, and the usual XML tricks
        ("DOCTYPE in UTF-16LE, no BOM", "utf16.zip",
         zip_bytes({"generated_3.toml": gen_toml.encode(),
                    env: (lol + "<mujoco><worldbody>&b;</worldbody></mujoco>").encode("utf-16-le")})),
        ("DOCTYPE after a BOM", "bom.zip", with_env("\ufeff" + lol + gen_xml)),
        ("include", "include.zip", world('<include file="/etc/passwd"/>')),
        ("mesh file", "mesh.zip", head('<asset><mesh name="m" file="/usr/share/m.stl"/></asset>')),
        ("zip slip", "slip.zip", zip_bytes({"../../evil.toml": zigzag.encode()})),
        ("zip slip, absolute", "abs.zip", zip_bytes({"/tmp/evil.toml": zigzag.encode()})),
        # 10., 11. numbers and names of the task
        ("process noise 1e200", "noise.toml", zigzag.replace("process_std_m = 0.002", "process_std_m = 1e200", 1).encode()),
        ("std 1e150", "std.toml", zigzag.replace("std_m = [0.05, 0.05, 0.05]", "std_m = [1e150, 1e150, 1e150]", 1).encode()),
        ("absolute task name", "absname.toml", zigzag.replace('name = "zigzag"', 'name = "/abs/path"', 1).encode()),
        ("climbing task name", "upname.toml", zigzag.replace('name = "zigzag"', 'name = "../../../../x"', 1).encode()),
        ("contact name with a path", "cname.toml", zigzag.replace('name = "table"', 'name = "a/b/../../x"', 1).encode()),
        ("HTML task name", "html.toml", zigzag.replace('name = "zigzag"', 'name = "<img src=x onerror=alert(1)>"', 1)
         .encode()),
    ]
