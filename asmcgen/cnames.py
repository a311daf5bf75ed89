"""The C names a configuration's `name` must not take, found at run time.

A `name` becomes file names (`NAME.h`, `NAME.c`, and `NAME.o` in a firmware build) and the prefix
of file-scope symbols (`NAME_step`, `NAME_real`, `NAME_STATUS_OK`). It must therefore not be:
- a C99 keyword;
- the stem of a header that the generated code or the firmware includes (`math`, `stdio`, `time`:
  the generated `NAME.h` would hide the system's, as `-I` puts it first);
- the stem of a file of `firmware_stub/` (`main`, `mixer`: two objects of the same name);
- a file-scope identifier of the firmware, or a prefix of one (`mixer` of `mixer_forces`, `nav`
  of `NAV_FRAME_SIZE`): the generated symbols would collide with it.
These are read from `firmware_stub/` and `templates/` each time, not listed by hand, since the
firmware grows. This module imports nothing of asmcgen.
"""

from __future__ import annotations

import functools
import re
from importlib import resources
from pathlib import Path

C_KEYWORDS = frozenset(
    """auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef union
    unsigned void volatile while _Bool _Complex _Imaginary""".split()
)

_SYSTEM_INCLUDE = re.compile(r"^\s*#\s*include\s*<([^>]+)\.h>", re.M)
_DEFINE = re.compile(r"^\s*#\s*define\s+([A-Za-z_]\w*)", re.M)
# A file-scope declaration or definition starts in column 0: `type name(` or `} name;`.
_FUNCTION = re.compile(r"^[A-Za-z_][\w \t\*]*?\b([A-Za-z_]\w*)\s*\(", re.M)
_TYPEDEF = re.compile(r"^\}\s*([A-Za-z_]\w*)\s*;|^typedef\b[^;{]*?\b([A-Za-z_]\w*)\s*;", re.M)
_NOT_NAMES = C_KEYWORDS | {"defined"}


def _package_dir(name: str) -> Path | None:
    """`NAME/` inside an installed wheel, else the top-level one of a source checkout."""
    packaged = Path(str(resources.files("asmcgen"))) / name
    if packaged.is_dir():
        return packaged
    checkout = Path(__file__).resolve().parents[1] / name
    return checkout if checkout.is_dir() else None


def _sources(folder: Path | None, patterns: tuple[str, ...]) -> list[Path]:
    if folder is None:
        return []
    return sorted(p for pattern in patterns for p in folder.glob(pattern) if p.is_file())


@functools.lru_cache(maxsize=1)
def taken() -> tuple[frozenset[str], frozenset[str], frozenset[str]]:
    """(stems of the system headers included, firmware file stems, firmware identifiers)."""
    firmware = _sources(_package_dir("firmware_stub"), ("*.c", "*.h"))
    templates = _sources(_package_dir("templates"), ("*.j2",))
    headers, identifiers = set(), set()
    for path in firmware + templates:
        text = path.read_text(encoding="utf-8", errors="replace")
        headers |= {h.split("/")[-1] for h in _SYSTEM_INCLUDE.findall(text)}
        if path in firmware:
            identifiers |= set(_DEFINE.findall(text)) | set(_FUNCTION.findall(text))
            identifiers |= {a or b for a, b in _TYPEDEF.findall(text)}
    stems = {p.stem for p in firmware}
    return frozenset(headers), frozenset(stems), frozenset(identifiers - _NOT_NAMES)


def refusal(name: str) -> str | None:
    """Why `name` cannot be a configuration's name, or None when it can."""
    if name in C_KEYWORDS:
        return f"{name!r} is a reserved word in C"
    if name.startswith("_"):
        return (
            f"{name!r} starts with an underscore: such file-scope names (and their upper-case "
            f"macros) are reserved for the C implementation (C99 7.1.3)"
        )
    if "__" in name or name.endswith("_"):
        return (
            f"{name!r} would make symbols with a double underscore ({name}_step), reserved "
            f"for the implementation"
        )
    headers, stems, identifiers = taken()
    lower = name.lower()
    if lower in {h.lower() for h in headers}:
        return f"{name!r} is the name of the C header <{name}.h>, which {name}.h would hide"
    if lower in {s.lower() for s in stems}:
        return f"{name!r} is the name of a file of the firmware ({name}.c/{name}.h)"
    for ident in sorted(identifiers):
        if ident.lower().startswith(lower + "_"):
            return (
                f"{name!r} collides with the firmware's symbol {ident} (the generated code "
                f"declares {name}_* and {name.upper()}_*)"
            )
    return None
