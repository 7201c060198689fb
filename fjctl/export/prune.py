"""Drop the ``static`` functions and tables an exported translation unit never uses.

The blocks' C brings whole runtime files and robot models, of which a given
unit calls a part (a model's potential energy, the Pade tables of degrees an
export never evaluates...).  ``-Wall`` warns of every unused ``static``
function and constant, and the export must build with ``-Werror``; removing
them also keeps the object small on a microcontroller.  The C is split into
its top-level items (comments and preprocessor lines respected), and a
``static`` item survives only when a chain of references leads to it from
an item with external linkage (the interface functions).
"""

from __future__ import annotations

import re

__all__ = ["prune_unused", "top_level_items"]

_IDENT = re.compile(r"[A-Za-z_]\w*")
_STATIC_NAME = re.compile(r"^\s*static\b[^(=\[;{]*?\b([A-Za-z_]\w*)\s*[(\[=]", re.DOTALL)


def _strip_comments(text: str) -> str:
    return re.sub(r"/\*.*?\*/|//[^\n]*", " ", text, flags=re.DOTALL)


def top_level_items(source: str) -> list[str]:
    """The top-level items of C ``source``, in order, each with its leading comments.

    An item ends at a ``;`` or a closing ``}`` (a function body) at brace
    depth zero, or with a preprocessor line.

    Parameters
    ----------
    source : str

    Returns
    -------
    list of str
        Their concatenation is ``source``.
    """
    items: list[str] = []
    start = i = depth = 0
    n = len(source)
    line_start = True
    while i < n:
        c = source[i]
        if source.startswith("/*", i):
            end = source.find("*/", i + 2)
            i = n if end < 0 else end + 2
            continue
        if source.startswith("//", i):
            end = source.find("\n", i)
            i = n if end < 0 else end
            continue
        if c == "#" and depth == 0 and line_start:
            end = source.find("\n", i)
            i = n if end < 0 else end + 1
            items.append(source[start:i])
            start, line_start = i, True
            continue
        if c == "\n":
            line_start = True
        elif not c.isspace():
            line_start = False
        if c == "{":
            depth += 1
        elif c == "}":
            depth -= 1
            if depth == 0:
                # a function body ends here; a struct or an initialiser goes on to its ';'
                head = _strip_comments(source[start:i]).split("{", 1)[0].strip()
                if not head.startswith(("typedef", "struct", "union", "enum")) \
                        and "=" not in head:
                    items.append(source[start:i + 1])
                    start = i + 1
        elif c == ";" and depth == 0:
            items.append(source[start:i + 1])
            start = i + 1
        i += 1
    if start < n:
        items.append(source[start:])
    return items


def prune_unused(source: str) -> str:
    """``source`` without the ``static`` functions and variables nothing external reaches.

    Parameters
    ----------
    source : str
        A C translation unit.

    Returns
    -------
    str
    """
    items = top_level_items(source)
    code = [_strip_comments(item) for item in items]
    defines: dict[str, int] = {}
    for k, text in enumerate(code):
        match = _STATIC_NAME.match(text)
        if match and not text.lstrip().startswith("typedef"):
            defines.setdefault(match.group(1), k)
    roots = [k for k, text in enumerate(code) if k not in defines.values()]
    keep = set(roots)
    stack = list(roots)
    while stack:
        k = stack.pop()
        for name in set(_IDENT.findall(code[k])):
            target = defines.get(name)
            if target is not None and target not in keep:
                keep.add(target)
                stack.append(target)
    return "".join(item for k, item in enumerate(items) if k in keep)
