"""Atomic stages, the project lock, kills and failed writes (docs/reliability.md)."""

import errno
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

from animrecon.cli import main
from animrecon.errors import AnimreconError
from animrecon.io.artifact import atomic_path, read_artifact, sha256_file, transaction
from tests.helpers import one_line_error
from tests.synth.test_synth_outputs import tiny  # noqa: F401  (the session fixture)

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def base(tiny, tmp_path_factory):  # noqa: F811
    root = tmp_path_factory.mktemp("rel") / "proj"
    shutil.copytree(tiny, root)
    shutil.copy(root / "truth" / "cameras.h5", root / "cameras.h5")
    assert main(["-p", str(root), "import-keypoints"]) == 0
    assert main(["-p", str(root), "segment-import"]) == 0
    assert main(["-p", str(root), "triangulate-bpst"]) == 0
    return root


@pytest.fixture
def project(base, tmp_path):
    dst = tmp_path / "proj"
    shutil.copytree(base, dst)
    return dst


def snapshot(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def python(code: str, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO, **kw)


def test_a_transaction_renames_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a")
    with pytest.raises(RuntimeError):
        with transaction():
            with atomic_path(a) as tmp:
                tmp.write_text("new a")
            assert a.read_text() == "old a"  # not before the block ends
            raise RuntimeError("b failed")
    assert a.read_text() == "old a" and not b.exists() and sorted(os.listdir(tmp_path)) == ["a.txt"]
    with transaction():
        for p in (a, b):
            with atomic_path(p) as tmp:
                tmp.write_text("new")
    assert a.read_text() == b.read_text() == "new"


def test_segment_import_hitting_a_file_size_limit_changes_nothing(project):
    """masks.h5 fits under the limit, frames.h5 does not: neither is replaced, no temporary
    is left, and the process ends with a one-line error (it used to crash inside HDF5)."""
    (project / "animrecon.yaml").write_text("segment_import:\n  open_px: 1\n")  # the new run would differ
    before = snapshot(project)
    limit = (project / "masks.h5").stat().st_size * 3
    assert (project / "frames.h5").stat().st_size > limit
    r = python(f"""
        import resource, sys
        resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
        from animrecon.cli import main
        sys.exit(main(["-p", {str(project)!r}, "segment-import"]))
    """)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and "File too large" in lines[0] and "frames.h5" in lines[0], lines
    assert snapshot(project) == before
    assert not list(project.rglob("*.tmp"))


def test_a_failed_report_write_keeps_every_output(project, capsys, monkeypatch):
    """triangulate-bpst's last write (its PNG) fails: points3d.h5 and .trc stay the old ones."""
    import animrecon.stages.triangulate as stage

    before = snapshot(project)

    def disk_full(path, *a, **k):
        with atomic_path(path) as tmp:
            tmp.write_bytes(b"partial")
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(stage, "report_png", disk_full)
    one_line_error(capsys, ["-p", project, "--force", "triangulate-bpst"], "triangulation.png", "No space left")
    assert snapshot(project) == before and not list(project.rglob("*.tmp"))


def test_a_kill_after_the_first_rename_is_redone_not_up_to_date(project, capsys):
    """SIGKILL right after points3d.h5 is renamed into place (before the TRC, the PNG and the
    stage record): the next run redoes the stage instead of calling it up to date."""
    (project / "animrecon.yaml").write_text("triangulate:\n  lambda_t: 0.5\n")
    png = project / "reports" / "triangulation.png"
    old_png = png.read_bytes()
    r = python(f"""
        import os, signal, sys
        real = os.replace
        def replace(src, dst):
            real(src, dst)
            if str(dst).endswith("points3d.h5"):
                os.kill(os.getpid(), signal.SIGKILL)
        os.replace = replace
        from animrecon.cli import main
        sys.exit(main(["-p", {str(project)!r}, "triangulate-bpst"]))
    """)
    assert r.returncode == -signal.SIGKILL
    assert png.read_bytes() == old_png and not (project / ".points3d.h5.stage.json").exists()
    assert list(project.rglob("*.tmp"))  # the dead run's temporaries ...
    assert main(["-p", str(project), "triangulate-bpst"]) == 0  # the next run, in this process
    err = capsys.readouterr().err
    assert "up to date" not in err, err
    assert png.read_bytes() != old_png
    assert not list(project.rglob("*.tmp"))  # ... are removed by the next writer
    record = json.loads((project / ".points3d.h5.stage.json").read_text())
    assert record["key"] == read_artifact(project / "points3d.h5").stage_key


HOLD = """
    import sys, time
    from pathlib import Path
    from animrecon.project import Project
    with Project(Path({root!r})).lock():
        print("held", flush=True)
        time.sleep(120)
"""


def test_a_second_writer_waits_or_fails_naming_the_holder(project, capsys):
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(HOLD.format(root=str(project)))],
                              stdout=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert holder.stdout.readline().strip() == "held"
        (project / "animrecon.yaml").write_text("project:\n  lock_wait_s: 0\n")
        before = snapshot(project)
        one_line_error(capsys, ["-p", project, "--force", "triangulate-bpst"], "another animrecon is writing",
                       f"pid {holder.pid}", "lock_wait_s")
        assert snapshot(project) == before
        holder.send_signal(signal.SIGKILL)  # a dead holder's lock is stale: the next writer takes it
        holder.wait()
        assert (project / ".animrecon.lock").exists()
        assert main(["-p", str(project), "--force", "triangulate-bpst"]) == 0
        assert not (project / ".animrecon.lock").exists()
    finally:
        holder.kill()
        holder.wait()


def test_concurrent_writers_take_turns_and_record_what_they_read(project, capsys):
    """import-calibration holds the lock (slowed inside it) while triangulate-bpst starts: the
    second waits for the first, and points3d.h5 records the cameras.h5 it read, the new one,
    in its stage key as in its inputs."""
    from animrecon.io.calibration_toml import read_calibration_toml, write_calibration_toml

    cams, meta = read_calibration_toml(project / "raw" / "calibration.toml")
    cams["t"][0] = cams["t"][0] + 1.0  # another calibration than the one there
    write_calibration_toml(project / "moved.toml", cams, meta)
    old_cameras = sha256_file(project / "cameras.h5")
    cfg = yaml.safe_load((project / "animrecon.yaml").read_text())
    cfg["triangulate"]["lambda_t"] = 0.5  # a fixed weight: the choice of one is not what this tests
    (project / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    writer = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        import animrecon.stages.import_calibration as stage
        from animrecon.cli import main
        real = stage.read_calibration
        def slow(*a, **k):
            print("inside", flush=True)
            time.sleep(3)
            return real(*a, **k)
        stage.read_calibration = slow
        sys.exit(main(["-p", {str(project)!r}, "import-calibration", "moved.toml"]))
    """)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert writer.stdout.readline().strip() == "inside"
        assert main(["-p", str(project), "--force", "triangulate-bpst"]) == 0
        assert writer.wait(timeout=300) == 0, writer.stderr.read()
    finally:
        writer.kill()
    err = capsys.readouterr().err
    assert "waiting for" in err, err
    now = sha256_file(project / "cameras.h5")
    assert now != old_cameras
    points = read_artifact(project / "points3d.h5", "animrecon.points3d")
    assert points.inputs["cameras"]["sha256"] == now
    assert main(["-p", str(project), "triangulate-bpst"]) == 0
    assert "up to date" in capsys.readouterr().err


def test_an_input_replaced_while_a_stage_runs_aborts_it(project, capsys, monkeypatch):
    import animrecon.core.triangulation as tri

    real = tri.bpst
    before = snapshot(project)

    def meanwhile(*a, **k):
        shutil.copy(project / "truth" / "cameras.h5", project / "cameras.h5.new")
        os.replace(project / "cameras.h5.new", project / "cameras.h5")  # another program's atomic write
        return real(*a, **k)

    monkeypatch.setattr(tri, "bpst", meanwhile)
    one_line_error(capsys, ["-p", project, "--force", "triangulate-bpst"], "cameras.h5", "changed while")
    assert snapshot(project) == before


def test_a_read_only_project_folder(project, capsys, monkeypatch):
    """As root a chmod does not stop writes, so the folder is made read-only the way the
    kernel reports it: every open for writing there fails with EROFS."""
    real = os.open

    def read_only(path, flags, *a, **k):
        if str(path).startswith(str(project)) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real(path, flags, *a, **k)

    monkeypatch.setattr(os, "open", read_only)
    before = snapshot(project)
    one_line_error(capsys, ["-p", project, "--force", "triangulate-bpst"], str(project),
                   "cannot write in this project folder", "Read-only")
    monkeypatch.undo()
    assert snapshot(project) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_chmod_read_only_project_folder(project, capsys):
    os.chmod(project, 0o555)
    try:
        one_line_error(capsys, ["-p", project, "--force", "triangulate-bpst"], "cannot write")
    finally:
        os.chmod(project, 0o755)


def test_a_stage_record_outlives_a_copy_and_notices_an_edit(project, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(project, copy, copy_function=shutil.copy)  # new mtimes, same bytes
    assert main(["-p", str(copy), "triangulate-bpst"]) == 0
    assert "up to date" in capsys.readouterr().err
    with open(copy / "points3d.h5", "ab") as f:
        f.write(b"\0")
    assert main(["-p", str(copy), "triangulate-bpst"]) == 0
    assert "up to date" not in capsys.readouterr().err


def test_the_lock_is_reentrant_and_leaves_no_file(project):
    from animrecon.project import Project

    with Project(project).lock():
        with Project(project).lock():  # a stage that runs another holds it once
            assert (project / ".animrecon.lock").exists()
        assert (project / ".animrecon.lock").exists()
    assert not (project / ".animrecon.lock").exists()


HOLD_PART = HOLD.replace(".lock()", ".lock(part={part!r})")


def test_parts_write_one_project_side_by_side_and_a_whole_stage_waits_for_them(project, capsys):
    from animrecon.project import Project

    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(HOLD_PART.format(root=str(project), part="fit-0-50"))],
                              stdout=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert holder.stdout.readline().strip() == "held"
        (project / "animrecon.yaml").write_text("project:\n  lock_wait_s: 0\n")
        with Project(project).lock(part="fit-40-100"):  # another part: at once
            assert (project / ".animrecon.lock.fit-40-100").exists()
        assert (project / ".animrecon.lock").exists()  # the other part still holds it
        with pytest.raises(AnimreconError, match="another animrecon is writing"):
            with Project(project).lock(part="fit-0-50"):  # the same part twice: no
                pass
        one_line_error(capsys, ["-p", project, "--force", "triangulate-bpst"], "another animrecon is writing")
    finally:
        holder.kill()
        holder.wait()
    assert main(["-p", str(project), "--force", "triangulate-bpst"]) == 0  # the part's end frees it
