import argparse

from converter.registration.cli import add_commands


def test_add_commands_parses():
    parser = argparse.ArgumentParser(prog="frankmj")
    add_commands(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["bench-registration", "synthetic", "--out", "x", "--json"])
    assert args.case == "synthetic" and args.json and callable(args.func)
