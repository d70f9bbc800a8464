"""The command line's help stays true to what the package has."""

from __future__ import annotations

import pytest

from converter.cli import main


def test_the_template_options_name_every_preset(capsys):
    """The --template help of the commands that take a preset names all of them (the list is typed
    in the parsers, which must not import the template package: 0.18 s)."""
    from converter.template import PRESETS

    for argv in (["template", "report", "--help"], ["export-mjcf", "--help"]):
        with pytest.raises(SystemExit):
            main(argv)
        text = " ".join(capsys.readouterr().out.split())
        for name in PRESETS:
            assert name in text, (argv, name)
