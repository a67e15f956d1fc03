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
