"""uvmaps.cli: one-line errors, and the command line recorded for an artefact's provenance."""

from __future__ import annotations

import subprocess
from dataclasses import dataclass

from uvmaps import cli


@dataclass
class _Config:
    n: int = 1


def test_invocation_names_the_running_command_and_the_checkout(capsys) -> None:
    seen = {}

    def run(cfg: _Config) -> int:
        if cfg.n < 0:
            raise ValueError("--n must not be negative")
        seen.update(cli.invocation())
        return cfg.n

    assert cli.cli_main("pkg.cmd", _Config, run, lambda c, r: f"n={r}", (ValueError,),
                        ["--n", "3"]) == 0  # fmt: skip
    assert seen["command"] == "python -m pkg.cmd --n 3"
    head = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()  # fmt: skip
    assert seen["commit"].removesuffix("-dirty") == head
    assert capsys.readouterr().out.strip() == "pkg.cmd: n=3"
    assert cli.cli_main("pkg.cmd", _Config, run, str, (ValueError,), ["--n", "-1"]) == 2
    assert capsys.readouterr().err.strip() == "pkg.cmd: error: --n must not be negative"


def test_write_config_records_the_package_versions(tmp_path) -> None:
    import json
    import platform

    import numpy
    import scipy

    record = cli.write_config(tmp_path / "config.json", _Config(n=2), extra=1)
    assert json.loads((tmp_path / "config.json").read_text()) == record
    assert record["n"] == 2 and record["extra"] == 1
    env = record["environment"]
    assert env["python"] == platform.python_version()
    assert env["packages"]["numpy"] == numpy.__version__
    assert env["packages"]["scipy"] == scipy.__version__
    assert set(env["packages"]) == set(cli.RECORDED_PACKAGES)


def test_table_main_prints_the_table_then_the_folder(tmp_path, capsys) -> None:
    def run(cfg: _Config):
        if cfg.n < 0:
            raise ValueError("--n must not be negative")
        (tmp_path / "table.md").write_text(f"| n |\n|---|\n| {cfg.n} |\n")
        return tmp_path

    assert cli.table_main("pkg.cmd", _Config, run, (ValueError,), ["--n", "4"]) == 0
    out = capsys.readouterr().out
    assert out == f"| n |\n|---|\n| 4 |\n\npkg.cmd: wrote {tmp_path}/\n"
    assert cli.table_main("pkg.cmd", _Config, run, (ValueError,), ["--n", "-1"]) == 2
    assert "pkg.cmd: error: --n must not be negative" in capsys.readouterr().err
