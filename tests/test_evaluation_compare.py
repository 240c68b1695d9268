"""evaluation.compare: paired differences of two evaluation runs, against scipy's paired t-test
and hand-computed means, on metrics.csv files written here."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from evaluation.compare import CompareConfig, main, run

COLUMNS = ["sample", "method", "yaw", "psnr_hidden", "psnr_diffuse_albedo",
           "psnr_specular_albedo", "psnr_normals"]  # fmt: skip


def _write(folder: Path, values: dict[str, dict], method: str = "mcg_ddim") -> Path:
    """values: sample -> {"hidden": {yaw: v}, "Ad": v, "As": v, "N": v}."""
    (folder / "reflectance_psnr").mkdir(parents=True)
    with open(folder / "reflectance_psnr" / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS)
        w.writeheader()
        for sample, v in values.items():
            for yaw, hidden in v["hidden"].items():
                row = {"sample": sample, "method": method, "yaw": yaw, "psnr_hidden": hidden,
                       "psnr_diffuse_albedo": "", "psnr_specular_albedo": "",
                       "psnr_normals": ""}  # fmt: skip
                if yaw == 0:
                    row.update(psnr_diffuse_albedo=v["Ad"], psnr_specular_albedo=v["As"],
                               psnr_normals=v["N"])  # fmt: skip
                w.writerow(row)
            w.writerow({"sample": sample, "method": "biharmonic", "yaw": 0, "psnr_hidden": 99.0})
    return folder


def _values(rng: np.random.Generator, n: int, shift: float = 0.0, noise: float = 1.0):
    return {
        f"s{i}": {
            "hidden": {y: 18 + shift + noise * rng.normal() for y in (0, 30, -30)},
            "Ad": 20 + shift + noise * rng.normal(),
            "As": 24 + noise * rng.normal(),
            "N": 44.0,
        }
        for i in range(n)
    }


def _table(out: Path) -> dict[str, list[str]]:
    rows = list(csv.reader((out / "table.csv").read_text().splitlines()))
    return {r[0]: r for r in rows[2:] if r}


def test_differences_and_intervals_match_a_paired_t_test(tmp_path):
    rng = np.random.default_rng(0)
    va, vb = _values(rng, 7), _values(rng, 7, shift=0.8)
    vb["extra"] = vb["s0"]  # a sample only B has is not paired
    a, b = _write(tmp_path / "a", va), _write(tmp_path / "b", vb)
    out = run(CompareConfig(a=[a], b=[b], out=tmp_path / "out"))
    table = _table(out)
    for measure, pick in (("Ad", lambda v: v["Ad"]),
                          ("hidden T 30°", lambda v: (v["hidden"][30] + v["hidden"][-30]) / 2),
                          ("hidden T 0°", lambda v: v["hidden"][0])):  # fmt: skip
        xa = np.array([pick(va[s]) for s in sorted(va)])
        xb = np.array([pick(vb[s]) for s in sorted(va)])
        ci = stats.ttest_rel(xb, xa).confidence_interval(0.95)
        row = table[measure]
        assert row[1] == "7"
        assert float(row[4]) == pytest.approx((xb - xa).mean(), abs=0.006)  # 2-3 decimals
        assert row[6] == f"[{ci.low:+.2f}, {ci.high:+.2f}]"
        assert row[7] == f"{int((xb > xa).sum())} of 7"
    # A constant difference has no spread: a zero-width interval at the difference.
    assert table["N"][4] == "0.000" and table["N"][6] == "[+0.00, +0.00]"
    assert (out / "compare.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "config.json").is_file()


def test_several_draws_on_a_side_are_averaged_per_sample(tmp_path):
    rng = np.random.default_rng(1)
    d1, d2, vb = _values(rng, 5), _values(rng, 5), _values(rng, 5)
    a1, a2 = _write(tmp_path / "a1", d1), _write(tmp_path / "a2", d2)
    b = _write(tmp_path / "b", vb)
    out = run(CompareConfig(a=[a1, a2], b=[b], out=tmp_path / "out"))
    xa = np.array([(d1[s]["Ad"] + d2[s]["Ad"]) / 2 for s in sorted(d1)])
    xb = np.array([vb[s]["Ad"] for s in sorted(d1)])
    assert float(_table(out)["Ad"][2]) == pytest.approx(xa.mean(), abs=0.006)
    assert _table(out)["Ad"][8] == "2 / 1"
    assert float(_table(out)["Ad"][4]) == pytest.approx((xb - xa).mean(), abs=0.006)


def test_bad_folders_are_named_and_exit_2(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    good = _write(tmp_path / "good", _values(np.random.default_rng(2), 3))
    code = main(["--a", str(empty), "--b", str(good), "--out", str(tmp_path / "out")])
    assert code == 2 and "empty" in capsys.readouterr().err
    code = main(["--a", str(good), "--b", str(good), "--method-b", "repaint",
                 "--out", str(tmp_path / "out")])  # fmt: skip
    assert code == 2 and "repaint" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
