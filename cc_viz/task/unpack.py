"""An uploaded file's bytes before anything reads them: plain names, sizes, a zip's members and
their compression (inflated in chunks, whatever the headers say), and UTF-8 text; and
:class:`UploadError`, what every check of an upload raises (``cc_viz.task.upload`` lists them all)."""

from __future__ import annotations

import io
import re
import zipfile

from cc_viz.task import toml_limits


MAX_FILE_BYTES = 1_000_000
MAX_ZIP_BYTES = 2_000_000
#: Zip members (the TOML, the XML, a folder and macOS's __MACOSX entries), checked before any is read.
MAX_MEMBERS = 8
#: Bytes all members of a zip may inflate to, together.
MAX_UNZIPPED_BYTES = 2_000_000
#: The only compressions read: deflate's output is bounded by each read, bz2's and LZMA's not.
ZIP_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflated"}
CHUNK_BYTES = 64 * 1024
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
SUFFIXES = (".toml", ".xml", ".zip")


class UploadError(ValueError):
    """An upload that was refused; ``problems`` has one line per problem (``str()`` joins them)."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


def _mb(n: int) -> str:
    return f"{n / 1e6:g} MB"


def check_name(name: object, what: str = "file") -> str | None:
    """The problem with an uploaded file name, or None: plain names only, nothing to escape with."""
    if not isinstance(name, str) or not name:
        return f"{what} has no name"
    if "/" in name or "\\" in name or name.startswith(("..", ".")) or ":" in name:
        return f"{what} name {name!r} is refused: give a plain file name (no folders, '../' or absolute paths)"
    if not _NAME.fullmatch(name):
        return f"{what} name {name!r} is refused: use letters, digits, '_', '-' and '.' (at most 64)"
    if not name.lower().endswith(SUFFIXES):
        where = name if what == "file" else f"{what} {name!r}"
        return f"{where}: only .toml (the task), .xml (its environment) or .zip (both) can be uploaded"
    return None


def unpack(name: str, content: bytes) -> dict[str, bytes]:
    """One uploaded file -> the files it holds (a zip's members; else itself), names and sizes checked."""
    problem = check_name(name)
    if problem:
        raise UploadError([problem])
    limit = MAX_ZIP_BYTES if name.lower().endswith(".zip") else MAX_FILE_BYTES
    if len(content) > limit:
        raise UploadError([f"{name}: {len(content):,} bytes; an uploaded {name.rsplit('.', 1)[-1]} file may be at "
                           f"most {_mb(limit)}"])
    if not content:
        raise UploadError([f"{name}: the file is empty"])
    if not name.lower().endswith(".zip"):
        return {name: content}
    return _unzip(name, content)


def _unzip(name: str, content: bytes) -> dict[str, bytes]:
    try:
        zf = zipfile.ZipFile(io.BytesIO(content))
        infos = zf.infolist()
    except (zipfile.BadZipFile, ValueError, OSError, NotImplementedError) as e:
        raise UploadError([f"{name}: not a valid zip file ({e})"]) from None
    if len(infos) > MAX_MEMBERS:  # before reading any: each member costs its inflation
        raise UploadError([f"{name}: {len(infos):,} members; an uploaded zip holds the task TOML and at most one "
                           f"environment XML (at most {MAX_MEMBERS} members)"])
    odd = sorted({i.compress_type for i in infos} - set(ZIP_METHODS))
    if odd:
        raise UploadError([f"{name}: compression method(s) {odd} refused; an uploaded zip's members must be stored "
                           "or deflated (a plain zip)"])
    files, problems, total = {}, [], 0
    for info in infos:
        if info.is_dir() or info.filename.startswith("__MACOSX/"):  # folders and macOS metadata: nothing to read
            continue
        member = f"{name}: {info.filename!r}"
        problem = check_name(info.filename, f"{name}: member")
        if problem is None and info.filename.lower().endswith(".zip"):
            problem = f"{member}: a zip inside the zip is refused"
        if problem is None and info.file_size > MAX_FILE_BYTES:
            problem = f"{member}: {info.file_size:,} bytes unpacked; a file may be at most {_mb(MAX_FILE_BYTES)}"
        if problem:
            problems.append(problem)
            continue
        try:
            data = _inflate(zf, info, MAX_FILE_BYTES, MAX_UNZIPPED_BYTES - total)
        except (zipfile.BadZipFile, RuntimeError, NotImplementedError, OSError, EOFError, ValueError) as e:
            problems.append(f"{member}: cannot be read ({e})")
            continue
        if data is None:
            problems.append(f"{member}: inflates to more than {_mb(MAX_FILE_BYTES)} (a file's limit), or the zip to "
                            f"more than {_mb(MAX_UNZIPPED_BYTES)} in all")
            break  # the budget is spent: nothing more is read
        total += len(data)
        files[info.filename] = data
    if problems:
        raise UploadError(problems)
    if not files:
        raise UploadError([f"{name}: the zip holds no files; put the task TOML and its environment XML in it"])
    return files


def _inflate(zf: zipfile.ZipFile, info: zipfile.ZipInfo, limit: int, budget: int) -> bytes | None:
    """A member's bytes, read in chunks (never trusting its header's size); None past ``limit``
    bytes or the zip's remaining ``budget``."""
    cap, chunks, n = min(limit, budget), [], 0
    with zf.open(info) as f:
        while True:
            chunk = f.read(CHUNK_BYTES)  # deflate: at most this much is inflated per read
            if not chunk:
                return b"".join(chunks)
            n += len(chunk)
            if n > cap:
                return None
            chunks.append(chunk)


def text_of(name: str, content: bytes) -> str:
    """An uploaded file's text: UTF-8 only (UTF-16/32 would hide a DOCTYPE from a check on bytes).

    Raises:
        UploadError: the encoding, named.
    """
    if content[:4] in (b"\x00\x00\xfe\xff", b"\xff\xfe\x00\x00") or content[:2] in (b"\xff\xfe", b"\xfe\xff") \
            or b"\x00" in content:
        raise UploadError([f"{name}: UTF-16 or UTF-32 text (a byte order mark or NUL bytes) is refused; save the file "
                           "as UTF-8"])
    try:
        return content.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise UploadError([f"{name}: not UTF-8 text ({e})"]) from None


def read_toml(name: str, content: bytes) -> dict:
    """An uploaded TOML's data (bounds scanned before ``tomllib``); UploadError naming the file."""
    text = text_of(name, content)
    try:
        return toml_limits.read(text)
    except ValueError as e:
        raise UploadError([f"{name}: {e}"]) from None
