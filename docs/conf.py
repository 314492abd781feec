"""Sphinx configuration of rig's documentation (built by tests/test_docs.py with -W).

Sphinx with numpydoc (as python-control and scipy are documented), MyST for the Markdown
pages (so that firmware_protocol/PROTOCOL.md, firmware/README.md and firmware/docs/*.md
are included where they live, never copied), myst-nb to render the tutorial notebook.
The notebook is executed by the build (nbclient, on the python3 kernel of the installed
ipykernel), so a notebook that no longer runs fails the build. No network is used: no
intersphinx.
"""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))

from rig._version import __version__  # noqa: E402

project = "rig"
author = "the rig developers"
copyright = "the rig developers"
release = version = __version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "myst_nb",
]
source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "jupyter_execute", ".jupyter_cache", "**/.ipynb_checkpoints"]
myst_enable_extensions = ["colon_fence", "dollarmath"]
myst_heading_anchors = 3

# The notebook is run on every build: a tutorial that rots fails the build.
nb_execution_mode = "force"
nb_execution_timeout = 300
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_execution_in_temp = True  # it writes logs/: in a temporary folder, not in docs/

autodoc_member_order = "bysource"
autodoc_typehints = "none"
autodoc_default_options = {"show-inheritance": False}
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()

html_theme = "furo"
html_title = f"rig {version}"
html_static_path: list[str] = []
templates_path: list[str] = []

suppress_warnings = ["myst.header"]  # included files (PROTOCOL.md) start below level 1


def _firmware_pages(app) -> None:
    """One page per firmware/docs/*.md, each an include of the file where it lives (the
    firmware's port guides are written there, beside the code), and an index of them."""
    folder = DOCS / "firmware" / "generated"
    folder.mkdir(parents=True, exist_ok=True)
    sources = sorted((ROOT / "firmware" / "docs").glob("*.md"))
    wanted = {f"{s.stem}.md": f"```{{include}} ../../../firmware/docs/{s.name}\n```\n" for s in sources}
    listing = "\n".join(Path(name).stem for name in wanted)
    body = (
        f"```{{toctree}}\n:maxdepth: 1\n\n{listing}\n```\n" if wanted
        else "There are no port guides in `firmware/docs/` yet.\n"
    )
    wanted["index.md"] = f"# Port guides (firmware/docs)\n\nOne page per peripheral kind, from `firmware/docs/*.md`.\n\n{body}"
    for old in folder.glob("*.md"):
        if old.name not in wanted:
            old.unlink()
    for name, text in wanted.items():
        page = folder / name
        if not page.exists() or page.read_text() != text:
            page.write_text(text)


def setup(app):
    app.connect("builder-inited", _firmware_pages)
