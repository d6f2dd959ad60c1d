"""Build the API reference (HTML) from the docstrings with pdoc: ``make docs``.

    python docs/build_api.py [OUTPUT_DIR]     # default: build/api (git-ignored)

Open ``OUTPUT_DIR/index.html``. pdoc imports the package and documents what each module's
``__all__`` exports (Google-style docstrings); TorchRL's base classes appear as inherited
members. The package loads its names lazily, so they are resolved here first.
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # dm_control picks its GL backend at import
os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

#: the annotations of TorchRL's own base classes that pdoc cannot resolve (not ours)
_UPSTREAM = ("BaseCollector", "_AcceptedKeys", "Storage")


def build(output: str | os.PathLike = "build/api") -> Path:
    """Write the HTML reference of ``firl_torchrl`` under ``output``; returns its index."""
    import pdoc
    import pdoc.render

    import firl_torchrl

    for name in firl_torchrl.__all__:  # the lazy names (pdoc reads the module's __dict__)
        setattr(firl_torchrl, name, getattr(firl_torchrl, name))
    pdoc.render.configure(
        docformat="google",
        footer_text=f"firl-torchrl {firl_torchrl.__version__}",
        show_source=False,
        math=True,  # the docstrings' .. math:: blocks (KaTeX, loaded by the browser)
    )
    _strip_role_tildes(pdoc)
    out = Path(output)
    with warnings.catch_warnings():
        for name in _UPSTREAM:
            warnings.filterwarnings("ignore", message=f".*Import of {name} failed.*")
        pdoc.pdoc("firl_torchrl", output_directory=out)
    return out / "index.html"


def _strip_role_tildes(pdoc) -> None:
    """Sphinx's ``:class:`~pkg.mod.Name``` (show the last part) would print its ``~``: drop it
    before pdoc converts the docstring (pdoc's ``docstrings.convert``; skipped if it moves)."""
    import functools
    import re

    convert = getattr(getattr(pdoc, "docstrings", None), "convert", None)
    if convert is None or getattr(convert, "_firl", False):
        return
    role = re.compile(r"(:\w+:`)~")

    @functools.lru_cache
    def without_tildes(docstring, docformat, source_file):
        return convert(role.sub(r"\1", docstring), docformat, source_file)

    without_tildes._firl = True
    pdoc.docstrings.convert = without_tildes


if __name__ == "__main__":
    print(f"API reference: {build(*sys.argv[1:2])}")
