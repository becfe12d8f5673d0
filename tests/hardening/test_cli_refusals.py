"""Command-line misuse exits non-zero with a message instead of doing something else."""

from jaxssl.cli import main


def test_scene_without_subcommand_exits_nonzero_with_help(capsys):
    assert main(["scene"]) == 2
    err = capsys.readouterr().err
    assert "usage:" in err and "show" in err and "subcommand is required" in err


def test_doa_demo_refuses_azimuth_out_of_range(capsys):
    for az in ("400", "-200", "nan"):
        assert main(["doa-demo", "--azimuth", az]) == 2
        assert "--azimuth: expected degrees in [-180, 360]" in capsys.readouterr().err
