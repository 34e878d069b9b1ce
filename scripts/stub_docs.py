"""Docstrings of the hand-written stub ``envs/kmpgym/_spdkmp.pyi``, written once in Rust.

    python scripts/stub_docs.py --check   # exit 1 listing public stub members without a docstring
    python scripts/stub_docs.py --write   # fill them in from the extension's runtime ``__doc__``

The Rust doc comments of the bindings (``rust/kmpgym-py``) are the one source: pyo3 exposes
them as ``__doc__``, and ``--write`` copies a missing one into the stub (single backticks
become reST's double ones). Members whose Rust side has no doc comment are reported, so that
the text is written there, not here. ``tests/test_stub_docs.py`` runs ``--check``.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import re
import sys
import textwrap
from pathlib import Path
from typing import Any

LINE_LENGTH = 100
STUB = Path(__file__).resolve().parents[1] / "envs" / "kmpgym" / "_spdkmp.pyi"


def public_members(tree: ast.Module) -> list[tuple[str, ast.FunctionDef | ast.ClassDef]]:
    """``(dotted name, node)`` of every public class, function, method and property (the
    constructor ``__new__`` is documented by its class)."""
    out: list[tuple[str, ast.FunctionDef | ast.ClassDef]] = []

    def visit(body: list[ast.stmt], prefix: str) -> None:
        for node in body:
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                out.append((prefix + node.name, node))
                visit(node.body, prefix + node.name + ".")
            elif isinstance(node, ast.FunctionDef) and not node.name.startswith("_"):
                out.append((prefix + node.name, node))

    visit(tree.body, "")
    return out


def runtime_doc(module: Any, dotted: str) -> str | None:
    obj: Any = module
    for part in dotted.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            return None
    doc = getattr(obj, "__doc__", None)
    if not doc or not doc.strip():
        return None
    return re.sub(r"(?<!`)`([^`]+)`(?!`)", r"``\1``", doc.strip())


def missing(tree: ast.Module) -> list[tuple[str, ast.FunctionDef | ast.ClassDef]]:
    seen: set[str] = set()
    out = []
    for name, node in public_members(tree):
        if ast.get_docstring(node) is None and name not in seen:
            out.append((name, node))
        seen.add(name)
    return out


def write(source: str, tree: ast.Module, module: Any) -> tuple[str, list[str]]:
    """The stub with each missing docstring filled from the runtime; the names without one."""
    lines = source.split("\n")
    undocumented = []
    # Bottom-up, so that earlier line numbers stay valid.
    todo = sorted(missing(tree), key=lambda item: -item[1].lineno)
    for name, node in todo:
        doc = runtime_doc(module, name)
        if doc is None or not isinstance(node, ast.FunctionDef):
            undocumented.append(name)
            continue
        end = node.end_lineno or node.lineno
        line = lines[end - 1]
        if not line.rstrip().endswith(": ..."):
            undocumented.append(name)
            continue
        indent = " " * (node.col_offset + 4)
        width = LINE_LENGTH - len(indent) - 6  # room for both quotes
        wrapped = [textwrap.fill(line, width) if line.strip() else "" for line in doc.split("\n")]
        body = "\n".join(wrapped).replace("\n", "\n" + indent)
        lines[end - 1] = line.rstrip()[: -len(" ...")]
        lines.insert(end, f'{indent}"""{body}"""')
    return "\n".join(lines), sorted(undocumented)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true")
    mode.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    source = STUB.read_text()
    tree = ast.parse(source)
    if args.check:
        names = [name for name, _ in missing(tree)]
        for name in names:
            print(f"{STUB.name}: {name} has no docstring (document it in rust/kmpgym-py)")
        return 1 if names else 0
    module = importlib.import_module("kmpgym._spdkmp")
    text, undocumented = write(source, tree, module)
    STUB.write_text(text)
    for name in undocumented:
        print(f"no runtime __doc__ for {name}: add a doc comment in rust/kmpgym-py")
    return 1 if undocumented else 0


if __name__ == "__main__":
    sys.exit(main())
