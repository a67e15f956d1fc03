"""Helpers shared by the CLI tests."""

from animrecon.cli import main


def one_line_error(capsys, args, *needles):
    """Run the CLI; expect exit 2 and exactly one stderr line, 'error: ...', holding ``needles``."""
    capsys.readouterr()
    assert main([str(a) for a in args]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    for n in needles:
        assert n in lines[0]


def project_copy(src, dst, monkeypatch, ignore=None):
    """A copy of the project ``src`` at ``dst``, made the current directory (paths given on
    the command line are the current directory's, as a user in the folder gives them)."""
    import shutil

    shutil.copytree(src, dst, ignore=ignore)
    monkeypatch.chdir(dst)
    return dst


def imported_copy(src, dst, section: str, values: dict):
    """A copy of a synth project with its true cameras as cameras.h5, masks and frames imported
    (segment-import), and config ``section`` set to ``values``."""
    import shutil

    import yaml

    shutil.copytree(src, dst)
    shutil.copy(dst / "truth" / "cameras.h5", dst / "cameras.h5")
    assert main(["-p", str(dst), "segment-import"]) == 0
    cfg = yaml.safe_load((dst / "animrecon.yaml").read_text()) or {}
    cfg[section] = values
    (dst / "animrecon.yaml").write_text(yaml.safe_dump(cfg))
    return dst
