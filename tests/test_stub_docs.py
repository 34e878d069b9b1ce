"""The stub's docstrings have one source, the Rust doc comments: every public member has one
(``scripts/stub_docs.py --write`` copies what pyo3 exposes as ``__doc__``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import kmpgym._spdkmp as ext

ROOT = Path(__file__).resolve().parents[1]


def test_every_public_stub_member_has_a_docstring() -> None:
    out = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "stub_docs.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stdout


def test_the_runtime_documents_what_the_stub_says() -> None:
    """The text is written in Rust: the runtime has a docstring for every public class and
    for the members the script filled in."""
    for name in ext.__all__:
        obj = getattr(ext, name)
        if isinstance(obj, type):
            assert obj.__doc__ and obj.__doc__.strip(), name
            for attr, member in vars(obj).items():
                if not attr.startswith("_"):
                    assert getattr(member, "__doc__", None), f"{name}.{attr}"
