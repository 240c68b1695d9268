"""The dataset command: format, determinism, resumption after SIGKILL, shards, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import tyro

from datagen.render_uv import RenderUVConfig, main, run
from envmaps.io import list_envmaps
from uvmaps.dataset_id import dataset_sha256
from uvmaps.image_io import read_exr, write_exr

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--num-subjects", "5", "--per-subject", "2", "--res", "16", "--spp", "2",
        "--max-depth", "2", "--generated-envmaps", "0"]  # fmt: skip


@pytest.fixture(scope="module")
def envdir(tmp_path_factory) -> Path:
    """Six small maps (the shipped ones downsampled): enough for disjoint split lighting."""
    from envmaps.io import read_envmap

    folder = tmp_path_factory.mktemp("envmaps")
    for path in list_envmaps(ROOT / "envmaps")[::4][:6]:
        env = read_envmap(path)
        write_exr(folder / path.name, env.reshape(16, 8, 32, 8, 3).mean((1, 3)))
    return folder


def _cfg(out: Path, envdir: Path, *extra: str) -> RenderUVConfig:
    import tyro

    return tyro.cli(RenderUVConfig, args=["--envmaps", str(envdir), "--out", str(out), *TINY,
                                          *extra])  # fmt: skip


def _maps(out: Path) -> dict[str, bytes]:
    """Every sample file's decoded contents (EXR bytes on disk may embed nothing else)."""
    data = {}
    for folder in sorted((out / "samples").iterdir()):
        for f in sorted(folder.iterdir()):
            data[f"{folder.name}/{f.name}"] = f.read_bytes()
    return data


@pytest.fixture(scope="module")
def reference(tmp_path_factory, envdir) -> Path:
    out = tmp_path_factory.mktemp("ref") / "ds"
    summary = run(_cfg(out, envdir), progress=False)
    assert summary["complete"] and summary["written"] == 10
    return out


def test_manifest_describes_the_dataset(reference: Path) -> None:
    m = json.loads((reference / "manifest.json").read_text())
    assert m["schema_version"] == 1 and m["uv_size"] == [16, 16]
    assert {c["name"] for c in m["channels"]} >= {"texture", "diffuse_albedo", "normals"}
    need = {"id", "subject", "split", "envmap", "rotation_deg", "exposure", "ita_before",
            "ita_after", "seed"}  # fmt: skip
    assert len(m["samples"]) == 10 and all(need <= set(r) for r in m["samples"])
    splits = m["splits"]
    subjects = [set(splits[s]["subjects"]) for s in ("train", "val", "test")]
    assert sum(map(len, subjects)) == 5
    assert len(set.union(*subjects)) == 5  # no subject in two splits
    # The test split is lit only by maps that no training sample uses.
    train_maps = {r["envmap"] for r in m["samples"] if r["split"] == "train"}
    test_maps = {r["envmap"] for r in m["samples"] if r["split"] == "test"}
    assert test_maps and not (train_maps & test_maps)
    for r in m["samples"]:
        folder = reference / "samples" / r["id"]
        texture = read_exr(folder / "texture.exr")
        assert texture.shape == (16, 16, 3) and np.isfinite(texture).all()
        assert read_exr(folder / "specular_albedo.exr").shape == (16, 16, 1)
        n = read_exr(folder / "normals.exr")
        assert np.allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-3)
    packed = np.load(reference / "packed" / "train.npy")
    ids = m["packed"]["splits"]["train"]["ids"]
    assert packed.shape == (len(ids), 16, 16, 10) and packed.dtype == np.float16
    assert 0.0 <= packed.min() and packed.max() <= 1.0


def test_same_config_same_bytes(reference: Path, envdir: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    run(_cfg(out, envdir), progress=False)
    assert _maps(out) == _maps(reference)
    a = json.loads((out / "manifest.json").read_text())
    b = json.loads((reference / "manifest.json").read_text())
    assert a == b
    assert dataset_sha256(out) == dataset_sha256(reference)
    other = tmp_path / "other"
    run(_cfg(other, envdir, "--seed", "1"), progress=False)
    assert _maps(other) != _maps(reference)
    assert dataset_sha256(other) != dataset_sha256(reference)


def test_dataset_sha256_ignores_the_commit_stamp_and_sees_every_packed_byte(
    reference: Path, envdir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A finished dataset merged again at another commit: the manifest's bytes change (its
    code_version), the content hash does not; one flipped byte of a packed array changes it."""
    import shutil

    import datagen.dataset.pack as pack
    from relightify.data import manifest_sha256

    out = tmp_path / "remerged"
    shutil.copytree(reference, out)
    monkeypatch.setattr(pack, "code_version", lambda: "relightify-toolkit 0.0.0 (0123456789ab)")
    summary = run(_cfg(out, envdir), progress=False)
    assert summary["written"] == 0 and summary["complete"]
    assert manifest_sha256(out) != manifest_sha256(reference)
    assert summary["dataset_sha256"] == dataset_sha256(reference)
    for name in ("packed/test.npy", "packed/val_face_mask.npy"):
        path = out / name
        original = path.read_bytes()
        flipped = bytearray(original)
        flipped[-1] ^= 1
        path.write_bytes(bytes(flipped))
        assert dataset_sha256(out) != dataset_sha256(reference), name
        path.write_bytes(original)
    assert dataset_sha256(out) == dataset_sha256(reference)
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["samples"][0]["exposure"] += 1e-9
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    assert dataset_sha256(out) != dataset_sha256(reference)
    (out / "packed" / "train.npy").unlink()
    with pytest.raises(ValueError, match=r"train\.npy"):
        dataset_sha256(out)


def test_shards_merge_into_the_single_run(reference: Path, envdir: Path, tmp_path: Path) -> None:
    out = tmp_path / "sharded"
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "datagen.render_uv",
                "--envmaps",
                str(envdir),
                "--out",
                str(out),
                *TINY,
                "--shard",
                f"{i}/2",
            ],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        for i in range(2)
    ]
    for p in procs:
        assert p.wait(timeout=300) == 0, p.stderr.read()
    if not (out / "manifest.json").exists():  # both finished at once: a re-run merges
        assert main(["--envmaps", str(envdir), "--out", str(out), *TINY, "--shard", "0/2"]) == 0
    assert _maps(out) == _maps(reference)
    assert json.loads((out / "manifest.json").read_text()) == json.loads(
        (reference / "manifest.json").read_text()
    )


def test_sigkill_then_resume(reference: Path, envdir: Path, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    args = [sys.executable, "-m", "datagen.render_uv", "--envmaps", str(envdir), "--out",
            str(out), *TINY]  # fmt: skip
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "samples").glob("face_*"))) < 3:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = {p.name: p.stat().st_mtime_ns for p in (out / "samples").glob("face_*")}
    assert 3 <= len(finished) < 10 and not (out / "manifest.json").exists()
    subprocess.run(args, cwd=ROOT, check=True, capture_output=True, timeout=300)
    for name, mtime in finished.items():  # finished samples were not redone
        assert (out / "samples" / name).stat().st_mtime_ns == mtime
    assert not list((out / "samples").glob(".tmp-*"))
    assert _maps(out) == _maps(reference)


@pytest.mark.parametrize("problem", ["empty", "broken", "res", "subject"])
def test_bad_input_leaves_no_manifest(problem: str, envdir: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    env = envdir
    extra: list[str] = []
    if problem == "empty":
        env = tmp_path / "no_maps"
        env.mkdir()
        expect = "no_maps"
    elif problem == "broken":
        env = tmp_path / "maps"
        env.mkdir()
        (env / "sky.exr").write_bytes(b"garbage")
        expect = "sky.exr"
    elif problem == "res":
        extra = ["--res", "0"]
        expect = "--res"
    else:
        subjects = tmp_path / "subjects"
        (subjects / "alice").mkdir(parents=True)
        (subjects / "alice" / "mesh.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\n"
                                                     "vt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")  # fmt: skip
        extra = ["--subjects", str(subjects)]
        expect = "alice"
    args = ["--envmaps", str(env), "--out", str(out), *TINY, *extra]
    proc = subprocess.run([sys.executable, "-m", "datagen.render_uv", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert expect in proc.stderr
    assert not (out / "manifest.json").exists()


def test_preview_of_the_dataset(reference: Path, tmp_path: Path) -> None:
    from datagen import preview
    from uvmaps.image_io import read_png

    out = tmp_path / "preview.png"
    assert preview.main([str(reference), "--n", "3", "--out", str(out)]) == 0
    assert read_png(out).std() > 0.05


def test_envmap_split_by_family_holds_out_every_family() -> None:
    """With the shipped maps, val and test each get maps of all four families, disjoint from
    train; "random" splits the whole set at once."""
    from datagen.dataset.plan import plan_dataset
    from envmaps import envmap_family

    names = [p.name for p in list_envmaps(ROOT / "envmaps")]
    subjects = [f"s{i:02d}" for i in range(20)]
    plan = plan_dataset(RenderUVConfig(), subjects, names)
    families = {envmap_family(n) for n in names}
    assert families == {"sun and sky", "overcast", "studio", "interior"}
    split = plan.envmap_split
    for s in ("val", "test"):
        assert {envmap_family(n) for n in split[s]} == families
        assert not set(split[s]) & set(split["train"])
    assert sorted(split["train"] + split["val"] + split["test"]) == sorted(names)
    old = plan_dataset(RenderUVConfig(split_envmaps="random"), subjects, names).envmap_split
    assert {envmap_family(n) for n in old["test"]} != families
    # The split follows the seed, not the listing order.
    again = plan_dataset(RenderUVConfig(), subjects, names[::-1]).envmap_split
    assert again == split


def test_train_envmaps_light_training_samples_only(
    reference: Path, envdir: Path, tmp_path: Path
) -> None:
    """--train-envmaps: the extra maps light training samples and nothing else; every val and
    test sample is the same, byte for byte, as without them; the config of a dataset made
    without the option is unchanged (so its dataset sha256 is)."""
    from envmaps.io import read_envmap

    extra = tmp_path / "extra"
    extra.mkdir()
    for i, path in enumerate(list_envmaps(envdir)[:3]):  # copies under new names, rolled
        write_exr(extra / f"rand_{i}.exr", np.roll(read_envmap(path), 7 * (i + 1), axis=1))
    out = tmp_path / "ds"
    run(_cfg(out, envdir, "--train-envmaps", str(extra), "--num-subjects", "12"), progress=False)
    base = tmp_path / "base"
    run(_cfg(base, envdir, "--num-subjects", "12"), progress=False)
    m = json.loads((out / "manifest.json").read_text())
    b = json.loads((base / "manifest.json").read_text())
    assert m["config"]["train_envmaps"] == str(extra) and "train_envmaps" not in b["config"]
    assert sorted(m["splits"]["train"]["envmaps"]) == sorted(
        b["splits"]["train"]["envmaps"] + [f"rand_{i}.exr" for i in range(3)]
    )
    used = {r["envmap"] for r in m["samples"] if r["split"] == "train"}
    assert used & {f"rand_{i}.exr" for i in range(3)}
    new, old = _maps(out), _maps(base)
    for r in b["samples"]:
        if r["split"] == "train":
            continue
        assert next(x for x in m["samples"] if x["id"] == r["id"]) == r
        files = [k for k in old if k.startswith(r["id"] + "/")]
        assert files and all(new[k] == old[k] for k in files)
    for s in ("val", "test"):
        assert np.array_equal(np.load(out / "packed" / f"{s}.npy"),
                              np.load(base / "packed" / f"{s}.npy"))  # fmt: skip
    clash = tmp_path / "clash"
    clash.mkdir()
    name = list_envmaps(envdir)[0].name
    (clash / name).write_bytes((envdir / name).read_bytes())
    args = ["--envmaps", str(envdir), "--out", str(tmp_path / "no"), *TINY,
            "--train-envmaps", str(clash)]  # fmt: skip
    proc = subprocess.run([sys.executable, "-m", "datagen.render_uv", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 2 and name in proc.stderr, proc.stderr
    assert not (tmp_path / "no").exists()


def test_generated_lighting_splits_by_family_and_keeps_named_maps_as_their_own_test_split() -> None:
    """With generated maps, the test split is lit by held-out generated maps of every family
    only, train and val never see them, and the shipped test maps light the same test subjects
    again in test_named (per_subject_named samples each, numbered after the test samples)."""
    from datagen.dataset.plan import NAMED_TEST, plan_dataset
    from envmaps import envmap_family
    from envmaps.generate import random_specs

    named = [p.name for p in list_envmaps(ROOT / "envmaps")]
    generated = [f"{spec.name}.exr" for spec in random_specs(60)]
    subjects = [f"s{i:02d}" for i in range(20)]
    cfg = RenderUVConfig(per_subject=3, per_subject_named=2)
    plan = plan_dataset(cfg, subjects, named, generated=generated)
    alone = plan_dataset(cfg, subjects, named).envmap_split
    split = plan.envmap_split
    assert set(split["test"]) <= set(generated)
    assert {envmap_family(n) for n in split["test"]} == {envmap_family(n) for n in named}
    assert split[NAMED_TEST] == alone["test"]
    seen = set(split["train"]) | set(split["val"])
    assert not seen & set(split["test"]) and not seen & set(split[NAMED_TEST])
    assert (
        set(alone["train"]) <= set(split["train"]) and set(generated) - set(split["test"]) <= seen
    )
    test_subjects = {s for s, sp in plan.subject_split.items() if sp == "test"}
    for name in test_subjects:
        mine = [s for s in plan.samples if s.subject == name]
        assert [s.split for s in mine] == ["test"] * 3 + [NAMED_TEST] * 2
        assert [s.id for s in mine] == [f"{name}_{k:02d}" for k in range(5)]
        assert all(s.envmap in split[s.split] for s in mine)
    others = [s for s in plan.samples if s.subject not in test_subjects]
    assert all(s.split != NAMED_TEST for s in others)


def test_the_command_makes_its_generated_maps_once_and_packs_the_named_test_split(
    envdir: Path, tmp_path: Path
) -> None:
    """--generated-envmaps N: the maps are made into OUT/envmaps_generated (with a stamp),
    reused by a second run, refused when the stamp differs; the manifest and packed arrays hold
    the test_named split of the test subjects."""
    out = tmp_path / "ds"
    small = ["--generated-envmaps", "12", "--generated-envmap-res", "32"]
    args = ["--envmaps", str(envdir), "--out", str(out), *TINY[:-2], *small]
    assert main(args) == 0
    folder = out / "envmaps_generated"
    maps = sorted(p.name for p in folder.glob("*.exr"))
    assert len(maps) == 12 and json.loads((folder / "generated.json").read_text())["random"] == 12
    manifest = json.loads((out / "manifest.json").read_text())
    splits = manifest["splits"]
    assert set(splits["test"]["envmaps"]) <= set(maps)
    assert splits["test_named"]["subjects"] == splits["test"]["subjects"]
    assert not set(splits["test_named"]["envmaps"]) & set(maps)
    packed = manifest["packed"]["splits"]["test_named"]
    ids = [r["id"] for r in manifest["samples"] if r["split"] == "test_named"]
    assert packed["ids"] == ids and np.load(out / packed["data"]).shape[0] == len(ids) > 0
    stamp = (folder / "generated.json").stat().st_mtime_ns
    assert main(args) == 0  # resumes: nothing made again
    assert (folder / "generated.json").stat().st_mtime_ns == stamp
    from datagen.dataset.config import DatasetError
    from datagen.dataset.inputs import make_generated_envmaps

    cfg = tyro.cli(RenderUVConfig, args=[*args[:-4], "--generated-envmaps", "13",
                                         "--generated-envmap-res", "32"])  # fmt: skip
    with pytest.raises(DatasetError, match="envmaps_generated: holds maps made with"):
        make_generated_envmaps(cfg, progress=False)
