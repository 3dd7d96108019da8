"""The repository stands alone: every path its text cites exists, and the README's snippets run.

* Cited paths: every ``docs/…``, ``tests/…``, ``benchmarks/…``, ``notebooks/…``,
  ``sixdof_jax/…`` and ``oracles/…`` path named in a docstring, comment, doc page, case file
  or notebook is a file or folder of this repository; every "docs/design.md section N" names a
  section that exists; no text cites a design document outside the repository.
* The README's Python snippets are executed exactly as printed, in order, in one namespace.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TEXT_SUFFIXES = {".py", ".md", ".ipynb", ".toml", ".csv"}
SKIP_DIRS = {".git", "__pycache__", ".pytest_cache", ".hypothesis", "build", "dist", "results",
             ".ipynb_checkpoints", ".venv"}
CITED = re.compile(r"(?<![\w./-])((?:docs|tests|benchmarks|notebooks|sixdof_jax|oracles)/"
                   r"[\w./-]*[\w/])")
DESIGN_SECTION = re.compile(r"docs/design\.md`?\s+(?:section|§)\s*(\d+)|"
                            r"docs/design\.md`?\s+sections\s+(\d+)\s+and\s+(\d+)")


def _text_files():
    for p in ROOT.rglob("*"):
        if p.is_file() and p.suffix in TEXT_SUFFIXES and not (SKIP_DIRS & set(p.parts)) \
                and "egg-info" not in str(p):
            yield p


EXTERNAL = re.compile(r"[\w.-]+/[\w.-]+\s+$")  # "owner/repo path": a file of another repository


def _citations():
    out = []
    for p in _text_files():
        if p.name == "test_docs.py":
            continue
        text = p.read_text(errors="replace")
        for m in CITED.finditer(text):
            if EXTERNAL.search(text[max(0, m.start() - 80):m.start()]):
                continue  # an attribution to another repository's file
            out.append((p.relative_to(ROOT), m.group(1).rstrip(".")))
    return out


def _exists(cited: str) -> bool:
    # a glob (``tests/data/nesc/*``) or a path; a module path may be cited without ``.py``
    if any(ch in cited for ch in "*?"):
        return any(ROOT.glob(cited))
    p = ROOT / cited
    return p.exists() or p.with_suffix(".py").exists()


def test_the_check_finds_citations():
    # guard against a regex that silently matches nothing
    cited = {c for _, c in _citations()}
    assert "docs/design.md" in cited and "tests/data/nesc/README.md" in cited, sorted(cited)[:20]


def test_every_cited_path_exists():
    missing = sorted({f"{src}: {c}" for src, c in _citations() if not _exists(c)})
    assert not missing, "cited paths that do not exist:\n" + "\n".join(missing)


def test_design_sections_cited_exist():
    design = (ROOT / "docs" / "design.md").read_text()
    sections = {int(n) for n in re.findall(r"^## (\d+)\.", design, flags=re.M)}
    assert sections == set(range(1, 7))
    bad = []
    for p in _text_files():
        for m in DESIGN_SECTION.finditer(p.read_text(errors="replace")):
            for n in filter(None, m.groups()):
                if int(n) not in sections:
                    bad.append(f"{p.relative_to(ROOT)}: section {n}")
    assert not bad, bad


def test_no_citation_of_a_document_outside_the_repository():
    bad = []
    for p in _text_files():
        if p.name == "test_docs.py":
            continue
        text = p.read_text(errors="replace")
        for pat in (r"(?<!docs/)DESIGN\.md", r"(?<![\w/])design section", r"\.\./shared",
                    r"tests/test_convergence"):
            if re.search(pat, text):
                bad.append(f"{p.relative_to(ROOT)}: {pat}")
    assert not bad, bad


def _readme_snippets():
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


@pytest.mark.slow
def test_readme_python_snippets_run_as_printed(tmp_path):
    snippets = _readme_snippets()
    assert len(snippets) >= 2
    script = tmp_path / "readme.py"
    script.write_text("\n".join(snippets))
    res = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    out = res.stdout.split("\n")
    # the first snippet prints the event, ok and the end time of NESC case 6
    assert out[0].startswith("completed True 30.0"), res.stdout
    # d(final altitude)/dC_D is positive (more drag, slower fall, higher at t_final)
    assert float(out[1]) > 0.0, res.stdout
    assert out[2] == "(100,) True", res.stdout
