"""animrecon batch on Dask: a local cluster and a real multi-process one, a broken folder among
good ones, a rerun that skips, a kill -9 half-way, a SLURM job script, and the HTML report."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from animrecon.cli import main
from tests.helpers import one_line_error, shared_synth

CHAIN = "import-keypoints,triangulate-bpst"
ENV = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")


def array_hash(path: Path) -> str:
    """SHA-256 over every dataset's name and values (not the file: it records when it was made)."""
    h = hashlib.sha256()
    with h5py.File(path, "r") as f:
        names = []
        f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        for n in sorted(names):
            h.update(n.encode())
            h.update(f[n][()].tobytes() if f[n].dtype.kind != "O" else repr(f[n][()].tolist()).encode())
    return h.hexdigest()


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> Path:
    """Five synth tiny projects (seeds 0-4) with their true cameras, and one whose DeepLabCut
    file is cut short."""
    root = tmp_path_factory.mktemp("sessions")
    for seed in range(5):
        src = shared_synth(tmp_path_factory, "tiny", "--seed", seed)
        shutil.copytree(src, root / f"bee{seed}")
        shutil.copy(root / f"bee{seed}" / "truth" / "cameras.h5", root / f"bee{seed}" / "cameras.h5")
    shutil.copytree(root / "bee0", root / "bee5")
    for f in (root / "bee5" / "raw" / "dlc").rglob("*.h5"):
        f.write_bytes(f.read_bytes()[:300])
    return root


@pytest.fixture(scope="module")
def sequential(sessions, tmp_path_factory) -> dict[str, str]:
    """The chain run folder by folder, one process per stage, as a user would: the hashes."""
    root = tmp_path_factory.mktemp("sequential")
    out = {}
    for seed in range(5):
        dst = root / f"bee{seed}"
        shutil.copytree(sessions / f"bee{seed}", dst)
        for stage in CHAIN.split(","):
            subprocess.run([sys.executable, "-m", "animrecon", "-q", "-p", str(dst), stage], check=True, env=ENV)
        out[f"bee{seed}"] = array_hash(dst / "points3d.h5")
    return out


def _batch(args: list[str], cwd: Path, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "animrecon", "batch", *args], cwd=cwd, env=ENV, capture_output=True,
                          text=True, timeout=600, **kw)


def test_batch_on_a_local_cluster_matches_sequential_runs_names_the_broken_folder_and_skips_on_rerun(
        sessions, sequential, tmp_path):
    work = tmp_path / "s"
    shutil.copytree(sessions, work)
    run = _batch(["bee*", "--stages", CHAIN, "--workers", "2"], work)
    assert run.returncode == 1, run.stderr  # one folder failed
    record = json.loads((work / "batch.json").read_text())
    by = {Path(r["folder"]).name: r["stages"] for r in record["results"]}
    assert sorted(by) == [f"bee{i}" for i in range(6)]
    for seed in range(5):
        assert [s["status"] for s in by[f"bee{seed}"]] == ["done", "done"]
        assert array_hash(work / f"bee{seed}" / "points3d.h5") == sequential[f"bee{seed}"]
        assert (work / f"bee{seed}" / "reports" / "batch.log").read_text().count("== ") == 2
    broken = by["bee5"]
    assert [s["status"] for s in broken] == ["failed", "not run"] and "bee5" in broken[0]["error"]
    assert "bee5" in run.stdout and "failed" in run.stdout  # the summary table names it
    html = (work / "report.html").read_text()
    assert all(f"bee{i}" in html for i in range(6))
    again = _batch(["bee[0-4]", "--stages", CHAIN, "--workers", "2"], work)
    assert again.returncode == 0, again.stderr
    record = json.loads((work / "batch.json").read_text())
    assert {s["status"] for r in record["results"] for s in r["stages"]} == {"skipped"}


def test_batch_joins_a_running_multi_process_cluster(sessions, sequential, tmp_path):
    work = tmp_path / "s"
    shutil.copytree(sessions, work, ignore=shutil.ignore_patterns("bee[345]"))
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--dashboard-address", ":0", "--scheduler-file", str(sched_file)], env=ENV,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(300):
            if sched_file.exists() and sched_file.read_text().strip():
                break
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        procs += [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                                    "--nworkers", "1", "--no-dashboard"], env=ENV, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL) for _ in range(2)]
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        run = _batch(["bee[0-2]", "--stages", CHAIN, "--scheduler", address], work)
        assert run.returncode == 0, run.stderr
        assert "2 workers" in run.stderr
        for seed in range(3):
            assert array_hash(work / f"bee{seed}" / "points3d.h5") == sequential[f"bee{seed}"]
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_a_batch_killed_half_way_continues_on_rerun(sessions, sequential, tmp_path):
    work = tmp_path / "s"
    shutil.copytree(sessions, work, ignore=shutil.ignore_patterns("bee[345]"))
    proc = subprocess.Popen([sys.executable, "-m", "animrecon", "batch", "bee[0-2]", "--stages", CHAIN, "--workers", "1"],
                            cwd=work, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.time() + 300
        while not (work / "bee0" / "points3d.h5").exists() and time.time() < deadline:
            time.sleep(0.2)
        os.kill(proc.pid, signal.SIGKILL)  # the batch process; its workers and their stage lose their parent
        proc.wait(30)
    except BaseException:
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    assert not (work / "batch.json").exists()
    try:
        run = _batch(["bee[0-2]", "--stages", CHAIN, "--workers", "2"], work)
    finally:
        try:  # whatever the killed batch left running (its workers, their stage)
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert run.returncode == 0, run.stderr
    record = json.loads((work / "batch.json").read_text())
    assert [s["status"] for s in record["results"][0]["stages"]] == ["skipped", "skipped"]
    for seed in range(3):
        assert array_hash(work / f"bee{seed}" / "points3d.h5") == sequential[f"bee{seed}"]
    assert not list(work.rglob("*.tmp"))  # no half-written file left behind


def test_batch_chunks_a_recording_into_parts_and_merges_them(sessions, tmp_path):
    work = tmp_path / "s"
    shutil.copytree(sessions / "bee0", work / "bee0")
    whole = tmp_path / "whole"
    shutil.copytree(sessions / "bee0", whole)
    for stage in CHAIN.split(","):
        subprocess.run([sys.executable, "-m", "animrecon", "-q", "-p", str(whole), stage], check=True, env=ENV)
    run = _batch(["bee0", "--stages", CHAIN, "--workers", "2", "--chunk-frames", "4", "--chunk-overlap", "1"], work)
    assert run.returncode == 0, run.stdout + run.stderr
    record = json.loads((work / "batch.json").read_text())
    stages = record["results"][0]["stages"]
    assert [s["status"] for s in stages] == ["done", "done"] and stages[1]["parts"] == 3  # 10 frames: 4 + 4 + 2
    assert "done (3 parts)" in run.stdout
    parts = sorted(p.name for p in (work / "bee0" / "parts").glob("points3d.*.h5"))
    assert parts == ["points3d.000000-000005.h5", "points3d.000003-000009.h5", "points3d.000007-000010.h5"]
    with h5py.File(work / "bee0" / "points3d.h5") as f, h5py.File(whole / "points3d.h5") as g, \
            h5py.File(whole / "truth" / "keypoints3d.h5") as truth:
        assert f["frames"][()].tolist() == g["frames"][()].tolist()
        err = [float(np.nanmedian(np.linalg.norm(a["keypoints"][()] - truth["keypoints"][()], axis=-1))) for a in (f, g)]
        assert err[0] < 1.25 * err[1], err  # parts of 3 to 6 frames, each with its own noise and lambda_t: near the whole run
        assert len(json.loads(f.attrs["parts"])) == 3
    again = _batch(["bee0", "--stages", CHAIN, "--workers", "2", "--chunk-frames", "4", "--chunk-overlap", "1"], work)
    assert again.returncode == 0, again.stderr
    assert {s["status"] for s in json.loads((work / "batch.json").read_text())["results"][0]["stages"]} == {"skipped"}


def test_slurm_dry_run_prints_the_job_script(tmp_path, capsys):
    pytest.importorskip("dask_jobqueue")
    assert main(["batch", str(tmp_path), "--stages", "fit", "--cluster", "slurm", "--dry-run", "--cores", "4",
                 "--memory", "16GB", "--walltime", "02:30:00", "--queue", "gpu", "--threads", "4"]) == 0
    script = capsys.readouterr().out
    for directive in ("#SBATCH -p gpu", "#SBATCH -n 1", "#SBATCH --cpus-per-task=4", "#SBATCH --mem=15G",
                      "#SBATCH -t 02:30:00", "export OMP_NUM_THREADS=4"):
        assert directive in script, directive
    assert "distributed.cli.dask_worker" in script and "--nthreads 1" in script  # one task at a time of 4 threads


def test_batch_bad_arguments_give_one_line_errors(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "p").mkdir()
    one_line_error(capsys, ["batch", "nothing*", "--stages", "fit"], "nothing*", "no project folder")
    one_line_error(capsys, ["batch", "p", "--stages", "fit,frobnicate"], "frobnicate", "not a stage")
    one_line_error(capsys, ["batch", "p"], "--stages", "--make")
    one_line_error(capsys, ["batch", "p", "--stages", "fit", "--make", "all"], "one of them")
    one_line_error(capsys, ["batch", "p", "--stages", "fit", "--dry-run"], "--cluster")
    one_line_error(capsys, ["batch", "p", "--stages", "fit", "--cluster", "lsf", "--dry-run"], "lsf")
    assert not (tmp_path / "batch.json").exists()


def test_report_holds_each_projects_row(tmp_path):
    import re

    for name, iou in (("a", 0.9), ("b", 0.7)):
        (tmp_path / name / "reports").mkdir(parents=True)
        (tmp_path / name / "reports" / "metrics.json").write_text(json.dumps(
            {"pairs": [{"pred": "fit_masks.h5", "gt": "truth/masks.h5", "masks": {"iou": iou}},
                       {"pred": "points3d.h5", "keypoints": {"headline": {"mpjpe": 0.4}}}]}))
    (tmp_path / "c" / "reports").mkdir(parents=True)  # nothing run yet
    assert main(["report", str(tmp_path / "a"), str(tmp_path / "b"), str(tmp_path / "c"), "-o", str(tmp_path / "r.html")]) == 0
    page = (tmp_path / "r.html").read_text()
    table = page[page.index("<table class='sortable' id='projects'>"):page.index("</table>")]
    rows = re.findall(r"<tr><td><a href=\"#(\w)\">", table)
    assert rows == ["a", "b", "c"]
    assert 'data-v="0.9"' in table and 'data-v="0.7"' in table and "http" not in page.replace("http-equiv", "")
