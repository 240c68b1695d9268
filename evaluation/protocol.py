"""The synthetic yaw protocol (a Multi-PIE-like Table 1 on held-out faces): see docs/protocol.md.

For each chosen test sample of a dataset (its subject's geometry and reflectance maps, its
environment map, rotation and exposure, all read from the dataset folder), the lit face is
photographed with ``datagen.camera.render_camera`` at each yaw, each photo is unwrapped to UV
through the true geometry (bilinear sampling, a depth test against the photo's own depth
buffer and a normal-to-view threshold), and two ground-truth textures are made: the dataset's
own normal-view texture ``T`` and a texture fused from many camera views of the same lit face.
Everything is returned at the model's resolution, in model space ([0, 1], sRGB as a camera
records it), and cached per sample (``ProtocolInputs.save`` / ``load``). With
``ProtocolConfig.fitted`` the same photos are unwrapped through the geometry that
``relightify.reconstruct`` fits to each of them instead (``evaluation.fitted``).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from relightify.reconstruct.unwrap import unwrap
from uvmaps.conventions import MAPS, camera_encode, model_space

__all__ = [
    "YAWS",
    "ProtocolConfig",
    "ProtocolError",
    "ProtocolInputs",
    "area_downsample",
    "build_inputs",
    "choose_samples",
    "model_resolution",
    "pick_samples",
    "protocol_camera",
    "subject_mesh",
    "unit_normals",
]

YAWS = (0, 30, -30, 60, -60, 90, -90)
FUSION_VIEWS = (*[(y, 0.0) for y in (-90, -60, -30, 0, 30, 60, 90)], (0, 30.0), (0, -30.0))
"""(yaw, pitch) in degrees of the cameras whose views are fused into the multi-view truth."""
FUSION_POWER = 4
"""Each view's weight at a texel is cos(normal, view) ** FUSION_POWER (0 when facing away)."""


class ProtocolError(ValueError):
    """A dataset or option the protocol cannot use; the message names it."""


@dataclass(frozen=True)
class ProtocolConfig:
    """What determines the protocol's inputs (and so the cache key)."""

    res: int = 64
    """Resolution the methods complete and are scored at (the model's)."""
    unwrap_res: int = 128
    """Resolution of the unwrap (then area-averaged to ``res``, a texel known when all of its
    texels are)."""
    photo_size: int = 256
    """Square photo size in pixels."""
    photo_spp: int = 32
    fusion_spp: int = 32
    camera_distance: float = 0.6
    """Metres from the face's centre."""
    fov_x_deg: float = 30.0
    min_cos: float = 0.4
    """A texel is observed when its normal faces the camera with at least this cosine (OSTeC's
    threshold), it passes the depth test and its photo pixels are on the face."""
    depth_tolerance: float = 0.004
    """Metres: a texel farther than the photo's depth there by more than this is occluded."""
    yaws: tuple[int, ...] = YAWS
    fitted: bool = False
    """Unwrap each photo through the geometry fitted to it (dlib landmarks, the morphable-model
    fit; ``evaluation.fitted``) instead of the true geometry; a photo without a detected face
    has no input at that yaw."""

    def key(self) -> str:
        """A hash of the settings; ``fitted`` enters only when set, so that the true-geometry
        inputs keep the key they are cached under without it."""
        settings = asdict(self)
        if not self.fitted:
            del settings["fitted"]
        return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]


@dataclass
class ProtocolInputs:
    """One test sample under the protocol; maps (res, res, C) in model space [0, 1].

    partial: {yaw: (res, res, 3) the photo's texels (0 where unobserved)}; known: {yaw:
    (res, res) bool}; truth: the sample's full quadruple (res, res, 10) (``T`` the dataset's
    normal-view texture); fused_texture: (res, res, 3) the multi-view truth; face_mask: (res,
    res) bool, the scored region; geometry_normals: (res, res, 3) world-space unit normals of
    the true mesh (for the delighting baseline); photos: {yaw: (S, S, 3) sRGB} for figures
    (every photographed yaw, also those without an input). With a fitted geometry: fits, {yaw:
    the fit's JSON record (``evaluation.fitted.FittedView.info``)} for every photographed yaw,
    ``fitted`` false where no input was made; view_normals, {yaw: (res, res, 3) unit normals of
    the mesh that yaw was unwrapped through}; read both through ``normals(yaw)``."""

    sample_id: str
    subject: str
    envmap: str
    partial: dict[int, np.ndarray]
    known: dict[int, np.ndarray]
    truth: np.ndarray
    fused_texture: np.ndarray
    face_mask: np.ndarray
    geometry_normals: np.ndarray
    photos: dict[int, np.ndarray]
    has_reflectance: bool = True
    """False where the reflectance truth is unknown (a UVDB folder): not scored."""
    fits: dict[int, dict] = field(default_factory=dict)
    view_normals: dict[int, np.ndarray] = field(default_factory=dict)

    def normals(self, yaw: int) -> np.ndarray:
        """(res, res, 3) unit normals of the geometry the ``yaw`` view was unwrapped through."""
        return self.view_normals.get(yaw, self.geometry_normals)

    def hidden(self, yaw: int) -> np.ndarray:
        """(res, res) bool: the scored face texels that the ``yaw`` view does not see (where
        the hidden-texture PSNR is taken)."""
        return self.face_mask & ~(self.known[yaw] & self.face_mask)

    def save(self, path: Path) -> None:
        from uvmaps.image_io import atomic_path

        arrays = {
            "truth": self.truth,
            "fused_texture": self.fused_texture,
            "face_mask": self.face_mask,
            "geometry_normals": self.geometry_normals,
        }
        for yaw in self.partial:
            arrays[f"partial_{yaw}"] = self.partial[yaw]
            arrays[f"known_{yaw}"] = self.known[yaw]
        for yaw, photo in self.photos.items():
            arrays[f"photo_{yaw}"] = photo
        for yaw, normals in self.view_normals.items():
            arrays[f"normals_{yaw}"] = normals
        meta = json.dumps({"sample_id": self.sample_id, "subject": self.subject,
                           "envmap": self.envmap, "yaws": list(self.partial),
                           "photo_yaws": list(self.photos), "fits": self.fits,
                           "has_reflectance": self.has_reflectance})  # fmt: skip
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, meta=np.frombuffer(meta.encode(), np.uint8), **arrays)

    @classmethod
    def load(cls, path: Path) -> ProtocolInputs:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            yaws = [int(y) for y in meta["yaws"]]
            photo_yaws = [int(y) for y in meta.get("photo_yaws", yaws)]
            fits = {int(y): info for y, info in meta.get("fits", {}).items()}
            normals = {y: z[f"normals_{y}"] for y in yaws if f"normals_{y}" in z}
            return cls(
                meta["sample_id"], meta["subject"], meta["envmap"],
                {y: z[f"partial_{y}"] for y in yaws}, {y: z[f"known_{y}"] for y in yaws},
                z["truth"], z["fused_texture"], z["face_mask"], z["geometry_normals"],
                {y: z[f"photo_{y}"] for y in photo_yaws}, meta.get("has_reflectance", True),
                fits, normals,
            )  # fmt: skip


def area_downsample(image: np.ndarray, res: int) -> np.ndarray:
    """(H, W, C) or (H, W) -> (res, res, ...) box mean; H and W multiples of res."""
    h, w = image.shape[:2]
    if h % res or w % res:
        raise ProtocolError(f"cannot box-downsample {h}x{w} to {res}: not a multiple")
    f = h // res
    return image.reshape(res, f, res, f, *image.shape[2:]).mean((1, 3))


def model_resolution(texels: np.ndarray, observed: np.ndarray, res: int
                     ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """An unwrap's (R, R, 3) encoded texels and (R, R) observed mask -> the model's partial
    texture (res, res, 3) float32 (0 where unobserved) and known mask (res, res) bool: box
    means, a texel known only when all of its sub-texels are (no texel mixes seen and unseen)."""
    known = area_downsample(observed.astype(np.float32), res) >= 1.0 - 1e-6
    partial = area_downsample(texels * observed[..., None], res) * known[..., None]
    return partial.astype(np.float32), known


def unit_normals(normals: np.ndarray, res: int) -> np.ndarray:
    """(R, R, 3) normals of a UV raster -> (res, res, 3) float32: box means, renormalised."""
    out = area_downsample(normals, res)
    out /= np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), 1e-12)
    return out.astype(np.float32)


def protocol_camera(yaw: float, pitch: float, target: np.ndarray, cfg: ProtocolConfig, size: int):
    from datagen.camera import Camera

    a, b = np.radians(yaw), np.radians(pitch)
    offset = cfg.camera_distance * np.array([np.sin(a) * np.cos(b), np.sin(b),
                                             np.cos(a) * np.cos(b)])  # fmt: skip
    eye = tuple(float(v) for v in target + offset)
    return Camera.look_at(eye, tuple(float(v) for v in target), fov_x_deg=cfg.fov_x_deg,
                          width=size, height=size)  # fmt: skip


# ----------------------------------------------------------------------------- the dataset


def read_manifest(dataset: Path) -> dict:
    """The dataset's ``manifest.json``; an error with the command that builds it when missing."""
    path = Path(dataset) / "manifest.json"
    if not path.is_file():
        raise ProtocolError(
            f"{path}: no manifest.json; build the dataset first (make dataset-compact builds "
            "data/compact, the shipped checkpoint's dataset, in about 15 minutes)"
        )
    from relightify.data import read_manifest as read_json_object

    manifest = read_json_object(dataset)  # DataError naming the file: not JSON, not an object
    if "samples" not in manifest:
        raise ProtocolError(f"{path}: not a dataset manifest (no 'samples')")
    return manifest


def choose_samples(
    manifest: dict, split: str, n: int, exclude: frozenset[str] | set[str] = frozenset()
) -> list[dict]:
    """``n`` samples of ``split``, one per subject (none of ``exclude``), taking the subjects
    in sorted order and alternating the environment maps of the split so that each is used."""
    records = [
        r for r in manifest["samples"] if r["split"] == split and r["subject"] not in exclude
    ]
    if not records:
        raise ProtocolError(f"the dataset has no {split} samples")
    by_subject: dict[str, list[dict]] = {}
    for r in records:
        by_subject.setdefault(r["subject"], []).append(r)
    maps = sorted({r["envmap"] for r in records})
    chosen = []
    for i, subject in enumerate(sorted(by_subject)[:n]):
        want = maps[i % len(maps)]
        options = sorted(by_subject[subject], key=lambda r: (r["envmap"] != want, r["id"]))
        chosen.append(options[0])
    return chosen


def pick_samples(manifest: dict, split: str, ids: tuple[str, ...] | list[str]) -> list[dict]:
    """The samples named by ``ids`` (in that order), each checked to be in ``split``."""
    by_id = {r["id"]: r for r in manifest["samples"]}
    chosen = []
    for sample_id in ids:
        record = by_id.get(sample_id)
        if record is None:
            raise ProtocolError(f"--ids: no sample {sample_id!r} in the dataset")
        if record["split"] != split:
            raise ProtocolError(f"--ids: {sample_id} is in the {record['split']} split, not"
                                f" {split}")  # fmt: skip
        chosen.append(record)
    return chosen


def subject_mesh(manifest: dict, subject: str):
    from datagen.face_model import FaceModel

    record = next((s for s in manifest["subjects"] if s["name"] == subject), None)
    if record is None:
        raise ProtocolError(f"manifest.json has no subject record for {subject}")
    if record.get("source") == "embedded face model":
        model = FaceModel.default()
        return model.mesh(np.asarray(record["identity"]), np.asarray(record["expression"]),
                          name=subject)  # fmt: skip
    from datagen.subjects import load_subject

    return load_subject(record["source"]).mesh


def _envmap(dataset: Path, manifest: dict, name: str) -> np.ndarray:
    from datagen.dataset.inputs import GENERATED_FOLDER
    from envmaps import DEFAULT_FOLDER, read_envmap

    config = manifest["config"]
    folder = Path(config.get("envmaps", DEFAULT_FOLDER))
    candidates = [folder / name, Path(dataset) / folder / name, DEFAULT_FOLDER / name]
    candidates.append(Path(dataset) / GENERATED_FOLDER / name)  # --generated-envmaps
    if config.get("train_envmaps"):
        candidates.append(Path(config["train_envmaps"]) / name)
    for candidate in candidates:
        if candidate.is_file():
            return read_envmap(candidate)
    raise ProtocolError(f"environment map {name} of the dataset not found in {folder} or "
                        f"{Path(dataset) / GENERATED_FOLDER}")  # fmt: skip


def build_inputs(dataset: Path, manifest: dict, record: dict, cfg: ProtocolConfig,
                 seed: int = 0) -> ProtocolInputs:  # fmt: skip
    """Photograph, unwrap and fuse one test sample (see the module notes)."""
    from datagen.camera import render_camera
    from datagen.uv_bake import BakeSettings, SkinMaps, UVBaker
    from datagen.uv_raster import rasterize_uv
    from uvmaps.image_io import read_exr, read_png

    folder = Path(dataset) / "samples" / record["id"]
    stored = {name: read_exr(folder / spec.file) for name, spec in MAPS.items()}
    face_full = read_png(folder / "face_mask.png")[..., 0] > 0.5
    ds_res = stored["texture"].shape[0]
    if cfg.unwrap_res % cfg.res or ds_res % cfg.res:
        raise ProtocolError(
            f"the dataset's maps ({ds_res} px) and --unwrap-res {cfg.unwrap_res} must be "
            f"multiples of the model's {cfg.res} px"
        )
    mesh = subject_mesh(manifest, record["subject"])
    maps = SkinMaps(stored["diffuse_albedo"], stored["specular_albedo"], stored["normals"])
    env = _envmap(dataset, manifest, record["envmap"]) * np.float32(record["envmap_normalisation"])
    rot, exposure = float(record["rotation_deg"]), float(record["exposure"])
    depth = int(manifest["config"].get("max_depth", 3))
    # Truth: the dataset's quadruple at the model's resolution (as PackedSplit serves it).
    truth = area_downsample(model_space(**stored), cfg.res).astype(np.float32)
    face = area_downsample(face_full.astype(np.float32), cfg.res) >= 0.5
    raster = rasterize_uv(mesh, cfg.unwrap_res)
    target = raster.position[raster.face_mask].mean(0).astype(np.float64)
    # The multi-view truth: camera-view bakes from FUSION_VIEWS, weighted by cos^p of the view.
    baker = UVBaker(mesh, maps, env, rotation_deg=rot, exposure=exposure, max_depth=depth)
    num = np.zeros((ds_res, ds_res, 3))
    den = np.zeros((ds_res, ds_res, 1))
    ds_raster = rasterize_uv(mesh, ds_res)
    for k, (yaw, pitch) in enumerate(FUSION_VIEWS):
        cam = protocol_camera(yaw, pitch, target, cfg, 8)
        settings = BakeSettings(spp=cfg.fusion_spp, max_depth=depth, view="camera",
                                camera_position=tuple(cam.centre), seed=seed * 101 + k)  # fmt: skip
        radiance = baker.bake(settings)
        view = cam.centre - ds_raster.position
        view /= np.maximum(np.linalg.norm(view, axis=-1, keepdims=True), 1e-12)
        cos = np.clip((ds_raster.normal * view).sum(-1, keepdims=True), 0.0, None)
        num += cos**FUSION_POWER * radiance
        den += cos**FUSION_POWER
    fused = np.where(den > 1e-6, num / np.maximum(den, 1e-12), stored["texture"])
    fused_texture = area_downsample(camera_encode(fused), cfg.res).astype(np.float32)
    partial, known, photos = {}, {}, {}
    for yaw in cfg.yaws:
        cam = protocol_camera(yaw, 0.0, target, cfg, cfg.photo_size)
        render = render_camera(
            mesh, maps, env, cam, spp=cfg.photo_spp, max_depth=depth, rotation_deg=rot,
            exposure=exposure, seed=seed * 31 + yaw + 90,
        )  # fmt: skip
        radiance, observed = unwrap(render, cam, raster, cfg.min_cos, cfg.depth_tolerance)
        partial[yaw], known[yaw] = model_resolution(camera_encode(radiance), observed, cfg.res)
        photos[yaw] = camera_encode(render.image).astype(np.float32)
    normals = unit_normals(raster.normal, cfg.res)
    return ProtocolInputs(
        record["id"], record["subject"], record["envmap"], partial, known, truth,
        fused_texture, face, normals, photos,
    )  # fmt: skip
