"""The README promises only what the repository holds: every file it links to or names is
committed, and its building counts are those the sample city gives."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def _tracked() -> set[str]:
    """Files under version control (``git ls-files``): a file that exists only in this work
    tree (generated, ignored, not yet added) is not in the repository and does not count."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: which README links are committed cannot be told")
    r = subprocess.run(
        ["git", "-C", str(ROOT), "ls-files", "-z"], capture_output=True, text=True, timeout=60
    )
    if r.returncode != 0:
        pytest.skip(f"not a git checkout: git ls-files failed ({r.stderr.strip()[:100]})")
    return {f for f in r.stdout.split("\0") if f}


def _prose(text: str) -> str:
    """The README without its fenced code blocks (commands, whose paths are outputs)."""
    return re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)


def _references(text: str) -> list[str]:
    """Relative file links ``[x](path)`` and, in inline code, the words that name a path
    under one of the repository's top-level folders (``docs/benchmarks/growth.md``)."""
    prose = _prose(text)
    refs = []
    for target in re.findall(r"\]\(([^)\s]+)\)", prose):
        if not re.match(r"^[a-z][a-z0-9+.-]*:|^#", target):  # not a URL, not an anchor
            refs.append(target.split("#", 1)[0])
    for code in re.findall(r"`([^`\n]+)`", prose):
        refs += [w.rstrip(".,;:)") for w in code.split() if "/" in w]
    return refs


def test_every_file_the_readme_links_to_is_committed():
    tracked = _tracked()
    folders = {f.split("/", 1)[0] for f in tracked if "/" in f}
    dirs = {str(p) for f in tracked for p in Path(f).parents if str(p) != "."}
    text = README.read_text(encoding="utf-8")
    links = set(re.findall(r"\]\(([^)\s#]+)", _prose(text)))
    missing = []
    for ref in _references(text):
        path = ref.removeprefix("./")
        if ref not in links and path.split("/", 1)[0] not in folders:
            continue  # an output (results/, OUT/...), a strategy (DE/rand/1), a URL
        if path.rstrip("/") not in tracked and path.rstrip("/") not in dirs:
            missing.append(ref)
    assert not missing, f"README.md names files that are not committed: {missing}"


@pytest.mark.filterwarnings("ignore:.*cover no cell centre")  # the counts under test
def test_the_readme_building_counts_are_the_sample_citys():
    from uavpath import load_map

    text = README.read_text(encoding="utf-8")
    text = re.sub(r"\s+", " ", text)  # a phrase may be wrapped across lines
    m = re.search(r"\((\d[\d,]*) of the sample city's (\d[\d,]*) at 5 m, (\d[\d,]*) at 1e-4", text)
    assert m, "the README no longer states the footprints the centre rule drops"
    lost_5m, total, lost_deg = (int(v.replace(",", "")) for v in m.groups())
    on_deg = re.search(r"only (\d[\d,]*) of them cover a cell centre", text)
    read = re.search(r"all (\d[\d,]*) footprints are read", text)
    assert on_deg and read
    # margin 0 cells: the counts do not depend on the margin, and this skips the metric work
    deg = load_map(cell="1e-4deg", margin=0, raster="centre")
    five = load_map(cell="5m", margin=0, raster="centre")
    cons = load_map(cell="1e-4deg", margin=0)
    assert deg.meta["buildings_in_file"] == total == int(read.group(1).replace(",", ""))
    assert (deg.meta["footprints_lost"], five.meta["footprints_lost"]) == (lost_deg, lost_5m)
    assert deg.n_buildings == int(on_deg.group(1).replace(",", ""))
    assert cons.n_buildings == total  # "all ... are on every conservative grid"
