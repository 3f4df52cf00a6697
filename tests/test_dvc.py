"""The DVC pipeline on the smoke study, in scratch repositories: `dvc repro` builds every
output, `dvc metrics show` / `dvc plots show` work offline, a second repro does nothing, a
fresh clone rebuilds everything and leaves git clean, and `dvc exp run -S` works.

The scratch repository is this working tree's files (tracked and untracked, not ignored),
committed into a new git repository; nothing of the real working tree is touched.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

pytest.importorskip("dvc", reason="needs the pipeline extra: pip install -e '.[pipeline]'")

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DVC = BIN / "dvc"
STUDY = "smoke"
GIT_ID = {"GIT_AUTHOR_NAME": "test", "GIT_AUTHOR_EMAIL": "test@example.invalid",
          "GIT_COMMITTER_NAME": "test", "GIT_COMMITTER_EMAIL": "test@example.invalid"}

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not DVC.exists(), reason=f"no dvc next to {sys.executable}"),
    pytest.mark.skipif(shutil.which("git") is None, reason="needs git"),
    pytest.mark.skipif(not (ROOT / ".git").exists(), reason="needs a git checkout of the project"),
]


def env() -> dict[str, str]:
    e = {k: v for k, v in os.environ.items() if not k.startswith(("DISK_ASSEMBLY_", "DVC_", "GIT_"))}
    return {**e, **GIT_ID, "DVC_NO_ANALYTICS": "1", "PATH": f"{BIN}{os.pathsep}{e.get('PATH', '')}"}


def sh(*cmd: str | Path, cwd: Path, check: bool = True, timeout: float = 600) -> subprocess.CompletedProcess:
    r = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env(), capture_output=True, text=True, timeout=timeout)
    if check and r.returncode != 0:
        pytest.fail(f"{' '.join(map(str, cmd))} -> {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return r


def git_status(repo: Path) -> list[str]:
    return sh("git", "status", "--porcelain", "--untracked-files=all", cwd=repo).stdout.splitlines()


def copy_numba_cache(repo: Path) -> None:
    """Give the scratch copy this tree's compiled kernels (numba keys them by the source's
    mtime and size), so the test does not spend a minute compiling them again."""
    for src in (ROOT / "pipeline").rglob("__pycache__/*.nb[ic]"):
        dst = repo / src.relative_to(ROOT)
        if dst.parent.parent.is_dir():
            dst.parent.mkdir(exist_ok=True)
            shutil.copy2(src, dst)
    for py in (ROOT / "pipeline").rglob("*.py"):
        twin = repo / py.relative_to(ROOT)
        if twin.exists() and twin.read_bytes() == py.read_bytes():
            st = py.stat()
            os.utime(twin, ns=(st.st_atime_ns, st.st_mtime_ns))


@pytest.fixture(scope="module")
def repo(tmp_path_factory, warm) -> Path:
    """A scratch git repository with this tree's files, set to the smoke study, committed."""
    repo = tmp_path_factory.mktemp("dvc") / "repo"
    listed = sh("git", "ls-files", "-z", "--cached", "--others", "--exclude-standard", cwd=ROOT).stdout.split("\0")
    for rel in filter(None, listed):
        src = ROOT / rel
        if src.is_file():
            (repo / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, repo / rel)
    params = yaml.safe_load((repo / "params.yaml").read_text())
    params["study"] = STUDY
    (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    copy_numba_cache(repo)
    sh("git", "init", "-q", cwd=repo)
    sh("git", "add", "-A", cwd=repo)
    sh("git", "commit", "-qm", "scratch copy", cwd=repo)
    return repo


def log_stage_works(repo: Path) -> bool:
    return sh(sys.executable, "-m", "pipeline", "log", "--help", cwd=repo, check=False).returncode == 0


def targets(repo: Path) -> list[str]:
    # the log stage is someone else's command: guard it, so the rest is tested regardless
    return [] if log_stage_works(repo) else ["analyse", "notebooks"]


@pytest.fixture(scope="module")
def built(repo) -> Path:
    sh(DVC, "repro", *targets(repo), cwd=repo)
    return repo


def test_repro_builds_every_output(built):
    d = built / "runs" / STUDY
    metrics = json.loads((d / "analysis" / "metrics.json").read_text())
    assert metrics["runs"] == 6 and set(metrics["goals"]) == {"a", "f"}
    assert len((d / "analysis" / "summary.csv").read_text().splitlines()) == 3
    assert {p.name for p in (d / "analysis" / "figures").glob("*.png")} >= {"fig6_npl.png", "success_rate.png"}
    assert {p.name for p in (built / "analysis" / "figures").glob("*.png")} >= {
        "fig6_npl.png", "fig7_rpl.png", "fig8_switches.png", "fig9_pi.png", "success_rate.png",
        "frames_easiest.png", "frames_hardest.png", "frames_worst.png"}
    assert "smoke study" in (built / "analysis" / "results" / "paper_comparison.md").read_text()
    if log_stage_works(built):
        names = [line.split()[0] for line in (d / "recordings.txt").read_text().splitlines()]
        assert len(names) == 6 and all((d / "recordings" / n).stat().st_size > 0 for n in names)


def test_metrics_and_plots_show_offline(built):
    shown = json.loads(sh(DVC, "metrics", "show", "--json", cwd=built).stdout)
    (metrics,) = [m["data"] for rev in shown.values() for m in rev["data"].values()]
    assert metrics["runs"] == 6
    plots = json.loads(sh(DVC, "plots", "show", "--json", cwd=built).stdout)
    assert {"npl", "rpl", "switches", "positioning_inaccuracy", "success_rate"} <= set(plots["data"])
    sh(DVC, "plots", "show", cwd=built)
    assert (built / "dvc_plots" / "index.html").exists()


def test_second_repro_does_nothing_and_git_sees_only_the_lock_and_figures(built):
    r = sh(DVC, "repro", *targets(built), cwd=built)
    assert "Running stage" not in r.stdout, r.stdout
    changed = {line[3:] for line in git_status(built)}
    # runs/ is git-ignored: DVC-cached tables and the recordings never show up
    assert all(p == "dvc.lock" or p.startswith(("analysis/figures/", "analysis/results/")) for p in changed), changed


def test_fresh_clone_rebuilds_everything_and_stays_clean(built, tmp_path):
    sh("git", "add", "-A", cwd=built)
    sh("git", "commit", "-qm", "built", cwd=built)
    clone = tmp_path / "clone"
    sh("git", "clone", "-q", str(built), str(clone), cwd=tmp_path)
    copy_numba_cache(clone)
    assert not (clone / "runs" / STUDY).exists()
    sh(DVC, "repro", *targets(clone), cwd=clone)
    assert git_status(clone) == []  # same hashes in dvc.lock, same committed figures
    for f in ("metrics.json", "summary.csv"):
        a = (built / "runs" / STUDY / "analysis" / f).read_bytes()
        assert (clone / "runs" / STUDY / "analysis" / f).read_bytes() == a, f

    # an experiment with a changed parameter, no remote, no network
    sh(DVC, "exp", "run", "analyse", "-S", "simulate.k3=26", "-n", "k3-26", cwd=clone)
    exps = json.loads(sh(DVC, "exp", "show", "--json", cwd=clone).stdout)
    text = json.dumps(exps)
    assert "k3-26" in text and '"k3": 26' in text and "success_rate" in text
