"""Every command's ``--help`` ends with examples, and each example is a command line its parser accepts."""

import shlex

import pytest

from indoorpose.cli.examples import EXAMPLES
from indoorpose.cli.main import _COMMANDS, build_parser


def test_every_command_has_examples():
    assert set(EXAMPLES) == set(_COMMANDS)


@pytest.mark.parametrize("command", sorted(_COMMANDS))
def test_each_example_parses_and_the_help_shows_it(command, capsys):
    parser = build_parser(command)
    for line in EXAMPLES[command]:
        argv = shlex.split(line, comments=True)
        assert argv[0] == command
        args = parser.parse_args(argv)  # argparse exits 2 on a line it does not accept
        assert args.command == command
    with pytest.raises(SystemExit):
        parser.parse_args([command, "--help"])
    out = capsys.readouterr().out
    assert "examples:\n  indoorpose " + command in out
    assert max(len(x) for x in out.split("examples:")[1].splitlines()) <= 100
