"""An uploaded environment (MJCF) checked before MuJoCo sees it: no DOCTYPE or entity, no include
or file reference, bounded elements and nesting (counted while streaming), only the elements of a
static world of primitive geoms, every number finite and in its range."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

from cc_viz.task.unpack import CHUNK_BYTES, UploadError, text_of


MAX_GEOMS = 100
#: Elements and nesting of an uploaded MJCF (adding elements to a spec grows with their square).
MAX_ELEMENTS = 1000
MAX_DEPTH = 16
#: Ranges of an uploaded world's numbers, by attribute; any other number: :data:`OTHER_RANGE`.
WORLD_RANGES = {
    "rgba": (0.0, 1.0), "diffuse": (0.0, 1.0), "specular": (0.0, 1.0), "ambient": (0.0, 1.0),
    "emission": (0.0, 1.0), "reflectance": (0.0, 1.0), "shininess": (0.0, 1.0),
    "size": (0.0, 10.0), "pos": (-10.0, 10.0), "fromto": (-10.0, 10.0), "friction": (0.0, 10.0),
    "margin": (0.0, 1.0), "gap": (0.0, 1.0), "density": (0.0, 1e5),
    "contype": (0, 2**32 - 1), "conaffinity": (0, 2**32 - 1),
}
OTHER_RANGE = (-1e4, 1e4)
#: Attributes holding names or keywords, not numbers.
_TEXT_ATTRIBUTES = frozenset({"name", "class", "childclass", "material", "texture", "target", "type", "mode",
                              "mesh", "hfield", "fluidshape", "content_type"})
_DECIMAL = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")
_NUMBERISH = re.compile(r"[+-]?(\.?\d|nan|inf)", re.IGNORECASE)
#: The MJCF elements an uploaded environment may use: a static world of primitive geoms.
MJCF_ELEMENTS = frozenset({"mujoco", "worldbody", "frame", "geom", "site", "light", "camera", "default", "asset",
                           "material"})
#: Attributes that name other files (MuJoCo's compiler dirs; ``file``, ``fileright``, ... of assets).
_DIR_ATTRIBUTES = ("meshdir", "texturedir", "assetdir")


def check_mjcf(name: str, content: bytes) -> list[str]:
    """Problems of an uploaded environment (empty: safe to hand to MuJoCo, which reads no other file)."""
    try:
        text = text_of(name, content)
    except UploadError as e:
        return e.problems
    if re.search(r"<!\s*(DOCTYPE|ENTITY)", text, re.IGNORECASE):
        return [f"{name}: a DOCTYPE or ENTITY declaration is refused (MJCF needs neither)"]
    try:
        root = _bounded_tree(name, text)  # text, not bytes: expat reads it as UTF-8, whatever it declares
    except UploadError as e:
        return e.problems
    except ET.ParseError as e:
        return [f"{name}: not well-formed XML: {e}"]
    if root.tag != "mujoco":
        return [f"{name}: the root element must be <mujoco>, got <{root.tag}>"]
    problems, others, geoms = [], set(), 0
    for el in root.iter():
        tag = el.tag if isinstance(el.tag, str) else "comment"
        refs = [f'{k}="{v}"' for k, v in el.attrib.items()
                if k.lower().startswith("file") or k.lower() in _DIR_ATTRIBUTES]
        if tag == "include":
            problems.append(f"{name}: <include {' '.join(refs)}> is refused: an upload is one environment file, "
                            "and no other file is read")
        elif refs:
            problems.append(f"{name}: <{tag} {' '.join(refs)}>: file references are refused (an upload holds only the "
                            "task TOML and this XML; use primitive geoms and rgba colours)")
        elif tag not in MJCF_ELEMENTS:
            others.add(tag)
        else:
            problems += _number_problems(name, tag, el.attrib)
        geoms += tag == "geom"
    if others:
        problems.append(f"{name}: element(s) {sorted(others)} are not allowed in an uploaded environment; allowed: "
                        f"{sorted(MJCF_ELEMENTS)}")
    if geoms > MAX_GEOMS:
        problems.append(f"{name}: {geoms} geoms; an uploaded environment may have at most {MAX_GEOMS}")
    return problems


def _bounded_tree(name: str, text: str) -> ET.Element:
    """The XML's root, parsed in chunks that stop at :data:`MAX_ELEMENTS` elements or
    :data:`MAX_DEPTH` levels (ET.ParseError if not well-formed; UploadError past the bounds)."""
    parser = ET.XMLPullParser(events=("start", "end"))
    root, count, depth = None, 0, 0

    def events():
        nonlocal root, count, depth
        for event, el in parser.read_events():
            if event == "end":
                depth -= 1
                continue
            root = el if root is None else root
            count, depth = count + 1, depth + 1
            if count > MAX_ELEMENTS:
                raise UploadError([f"{name}: more than {MAX_ELEMENTS} elements; an uploaded environment may have at "
                                   f"most {MAX_ELEMENTS}"])
            if depth > MAX_DEPTH:
                raise UploadError([f"{name}: elements nested more than {MAX_DEPTH} deep are refused"])

    for k in range(0, len(text), CHUNK_BYTES):
        parser.feed(text[k:k + CHUNK_BYTES])
        events()
    parser.close()
    events()
    if root is None:
        raise ET.ParseError("no element found")
    return root


def _number_problems(name: str, tag: str, attrib: dict[str, str]) -> list[str]:
    """Every number of an element finite and in its range (:data:`WORLD_RANGES`): a NaN colour
    would compile, then break every frame drawn of it."""
    out = []
    for key, value in attrib.items():
        tokens = value.split()
        if key in _TEXT_ATTRIBUTES or not any(_NUMBERISH.match(t) for t in tokens):
            continue
        lo, hi = WORLD_RANGES.get(key, OTHER_RANGE)
        if not all(_DECIMAL.fullmatch(t) and math.isfinite(float(t)) and lo <= float(t) <= hi for t in tokens):
            label = f'<{tag} name="{attrib["name"]}">' if "name" in attrib else f"<{tag}>"
            shown = value if len(value) <= 80 else value[:80] + "..."
            out.append(f'{name}: {label} {key}="{shown}": must be finite decimal numbers in [{lo:g}, {hi:g}]')
    return out
