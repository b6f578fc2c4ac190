"""Running the command line in-process in the tests, and the check of a refused command."""

from vreelab.cli import main


def run(capsys, *argv):
    """``python -m vreelab ARGV...`` in-process: (exit code, stdout, stderr)."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_refused(capsys, argv, *fragments, unwritten=()):
    """Exit 2, one ``vreelab: error:`` line holding every fragment, and no file in ``unwritten``;
    returns that line."""
    code, _, err = run(capsys, *argv)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("vreelab: error:"), err
    for fragment in fragments:
        assert str(fragment) in lines[0], (fragment, lines[0])
    for path in unwritten:
        assert not path.exists(), path
    return lines[0]
