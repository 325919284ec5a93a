"""Sphinx configuration of the fsi-cutfem documentation (``bash scripts/docs.sh``).

The pages that live elsewhere in the repository (README.md, scenes/README.md, results/README.md
and the literate demos ``demos/*.py`` with a jupytext header) are copied into ``_generated/``
at the start of every build, with their relative links rewritten, so they have one source.
The demos are converted, never executed: the test suite runs them.
"""

from __future__ import annotations

import os
import re
import shutil
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))

import fsi_cutfem  # noqa: E402,F401  (dolfinx_solver before dolfinx, as everywhere)

project = "fsi-cutfem"
author = "fsi-cutfem developers"
copyright = "the fsi-cutfem developers"
release = "0.1.0"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_title = "fsi-cutfem"

myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "description"
napoleon_google_docstring = True
napoleon_numpy_docstring = True

GEN = DOCS / "_generated"
JUPYTEXT_HEADER = "# ---\n# jupyter:"

# repository path -> page name in the site (relative to the docs folder)
PAGES = {
    "README.md": "_generated/overview",
    "scenes/README.md": "_generated/scenes",
    "results/README.md": "_generated/results",
}


def literate_demos() -> list[Path]:
    """Every ``demos/*.py`` that starts with a jupytext header (percent format)."""
    return sorted(p for p in (ROOT / "demos").glob("*.py")
                  if p.read_text().startswith(JUPYTEXT_HEADER))


LINK = re.compile(r"(!?\[[^\]]*\]\()([^)\s]+)(\))")


def rewrite_links(text: str, source: Path, page: Path) -> str:
    """Relative links of ``source`` (a repository file) made valid from ``page``."""
    pages = {(ROOT / k).resolve(): (DOCS / v).resolve() for k, v in PAGES.items()}
    for demo in literate_demos():
        pages[demo.resolve()] = (GEN / "tutorials" / demo.stem).resolve()

    def fix(m: re.Match) -> str:
        target = m.group(2)
        if re.match(r"^[a-z]+:", target) or target.startswith("#"):
            return m.group(0)
        path, _, frag = target.partition("#")
        full = (source.parent / path).resolve()
        if full in pages:                                      # another page of the site
            new = Path(_rel(pages[full], page.parent)).as_posix() + ".md"
        else:                                                  # a file of the repository
            new = Path(_rel(full, page.parent)).as_posix()
        return m.group(1) + new + ("#" + frag if frag else "") + m.group(3)

    return LINK.sub(fix, text)


def _rel(target: Path, start: Path) -> str:
    return os.path.relpath(target, start)


def demo_markdown(path: Path, page: Path) -> str:
    """A percent-format demo as MyST markdown: markdown cells as they are (links rewritten for
    ``page``), code cells as listings, and a download link to the script after the title."""
    import jupytext

    nb = jupytext.read(path)
    rel = path.relative_to(ROOT).as_posix()
    out = []
    for i, cell in enumerate(nb.cells):
        src = cell.source.rstrip()
        if not src:
            continue
        if cell.cell_type == "markdown":
            out.append(rewrite_links(src, path, page))
        else:
            out.append("```python\n" + src + "\n```")
        if i == 0:
            link = Path(_rel(path, page.parent)).as_posix()
            out.append(f"Source: [`{rel}`]({link}); run it from the repository root with "
                       f"`.venv/bin/python {rel}`.")
    return "\n\n".join(out) + "\n"


def generate_pages() -> None:
    if GEN.exists():
        shutil.rmtree(GEN)
    (GEN / "tutorials").mkdir(parents=True)
    for src, page in PAGES.items():
        target = DOCS / (page + ".md")
        target.write_text(rewrite_links((ROOT / src).read_text(), ROOT / src, target))
    demos = literate_demos()
    for demo in demos:
        target = GEN / "tutorials" / (demo.stem + ".md")
        target.write_text(demo_markdown(demo, target))
    toc = "\n".join(d.stem for d in demos)
    (GEN / "tutorials" / "index.md").write_text(
        "# Tutorials\n\nThe literate demos of `demos/` (files with a jupytext header, percent "
        "format). Each is a script: run it from the repository root.\n\n"
        f"```{{toctree}}\n:maxdepth: 1\n\n{toc}\n```\n")


generate_pages()
