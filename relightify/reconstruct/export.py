"""Export of a reconstruction: maps (PNG + EXR), ``mesh.obj`` + ``mesh.mtl``, ``face.glb`` and a
Mitsuba ``scene.xml``. Every file is written atomically (a temporary name in the destination
folder, then a rename), so a killed process never leaves a half-written file.

The maps come in model space (:mod:`uvmaps.conventions`, what ``split_maps`` of a quadruple
gives), each (H, W, C) float in [0, 1] with row 0 at the top of the texture (v = 1):

    name             C  model space                  PNG (8-bit)          EXR (float32, linear)
    texture          3  T, camera-encoded (sRGB)     as is (sRGB)         sRGB-decoded T / gain
    diffuse_albedo   3  Ad, sRGB-encoded             as is (sRGB)         sRGB-decoded Ad
    specular_albedo  1  As, linear reflectance       as is (linear grey)  As
    normals          3  (n + 1) / 2, OpenGL (+Y up)  as is ((n + 1) / 2)  n, renormalised to unit

The texture (the lit appearance: the photo's texels where observed, the completion elsewhere) is
a colour image for viewing; the other three are the relightable reflectance.

Standard deviations (``--samples K``) are in model-space units per channel: ``<name>_std.exr``
holds them raw; ``<name>_std.png`` is one grey channel, the root mean square over the map's
channels times :data:`STD_PNG_SCALE` (a standard deviation of 0.25 or more is white), linear
(not sRGB), so that the same grey means the same spread in every export.

Which file uses which map:

- ``mesh.mtl``: material ``relightify_albedo`` (the one ``mesh.obj`` uses): ``map_Kd`` =
  ``diffuse_albedo.png``, ``map_Ks`` = ``specular_albedo.png``, ``map_Bump -bm 1`` =
  ``normals.png`` (Blender's OBJ importer makes a tangent-space Normal Map node of
  ``map_Bump``; the MTL format has no standard normal-map key). A second material,
  ``relightify_texture``, has ``map_Kd`` = ``texture.png``: change ``usemtl`` in ``mesh.obj``
  to see the lit appearance instead of the albedo.
- ``face.glb`` (:func:`write_glb`): glTF 2.0, metallic-roughness PBR; see its docstring.
- ``scene.xml`` (:func:`write_scene_xml`): the BSDF of :mod:`datagen.scene`, its own copies of
  the maps in the form that BSDF needs, and an exposure-normalised copy of the environment map.
"""

from __future__ import annotations

import io
import json
import os
import struct
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from datagen.camera import Camera
from datagen.mesh import MeshData
from datagen.scene import SKIN_ROUGHNESS
from datagen.uv_bake import dilate_to_uncovered, to_mitsuba_tangent_space
from datagen.uv_raster import UVRaster, rasterize_uv
from envmaps import DEFAULT_FOLDER
from envmaps.io import read_envmap, write_envmap
from envmaps.latlong import normalise_exposure, to_mitsuba_rows
from uvmaps.conventions import (
    CAMERA_GAIN,
    MAPS,
    decode_normals,
    linear_to_srgb,
    srgb_to_linear,
)
from uvmaps.image_io import atomic_path, write_exr, write_png

__all__ = [
    "DEFAULT_SCENE_ENVMAP",
    "GLB_FILE",
    "GLTF_F0_FROM_IOR",
    "OBJ_FILE",
    "SCENE_FILE",
    "STD_PNG_SCALE",
    "ExportError",
    "linear_maps",
    "write_all",
    "write_glb",
    "write_maps",
    "write_obj",
    "write_scene_xml",
]

STD_PNG_SCALE = 4.0
"""``<name>_std.png`` = clip(STD_PNG_SCALE * rms std over channels, 0, 1)."""
GLTF_F0_FROM_IOR = 0.04
"""glTF's dielectric F0 at its default ior 1.5, ((1.5 - 1) / (1.5 + 1))^2."""
OBJ_FILE = "mesh.obj"
MTL_FILE = "mesh.mtl"
SCENE_FILE = "scene.xml"
GLB_FILE = "face.glb"
SCENE_TEXTURES = (
    "scene_diffuse_x2.exr",
    "scene_specular_x2.exr",
    "scene_normals_mitsuba.exr",
    "scene_envmap.exr",
)
DEFAULT_SCENE_ENVMAP = DEFAULT_FOLDER / "studio_3point.exr"
"""The shipped map ``scene.xml`` uses unless told otherwise."""
REFLECTANCE = ("diffuse_albedo", "specular_albedo", "normals")


class ExportError(ValueError):
    """A map or mesh that cannot be exported; the message names the map or field."""


def _stem(name: str) -> str:
    return Path(MAPS[name].file).stem if name in MAPS else name


def _check_map(name: str, image: np.ndarray) -> np.ndarray:
    data = np.asarray(image, dtype=np.float32)
    want = MAPS[name].width if name in MAPS else None
    if data.ndim == 2:
        data = data[..., None]
    if data.ndim != 3 or (want is not None and data.shape[2] != want):
        raise ExportError(f"map {name}: expected (H, W, {want}), got {np.shape(image)}")
    if not np.isfinite(data).all():
        raise ExportError(f"map {name}: contains NaN or infinity")
    return data


def _require(maps: dict[str, np.ndarray], names: tuple[str, ...]) -> dict[str, np.ndarray]:
    missing = [n for n in names if n not in maps]
    if missing:
        raise ExportError(f"maps: missing {missing}; have {sorted(maps)}")
    return {n: _check_map(n, maps[n]) for n in names}


def linear_maps(maps: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Model-space maps -> what the EXR files hold (see the module table): colour maps
    sRGB-decoded, the specular albedo as is, normals decoded to unit vectors (a zero vector,
    e.g. an encoded 0.5 grey, becomes +Z)."""
    out = {}
    for name, image in maps.items():
        data = _check_map(name, image)
        if name == "texture":
            out[name] = srgb_to_linear(data) / np.float32(CAMERA_GAIN)
        elif name == "diffuse_albedo":
            out[name] = srgb_to_linear(data)
        elif name == "normals":
            n = decode_normals(data)
            length = np.linalg.norm(n, axis=-1, keepdims=True)
            unit = n / np.maximum(length, 1e-12)
            out[name] = np.where(length > 1e-6, unit, np.float32([0.0, 0.0, 1.0]))
            out[name] = out[name].astype(np.float32)
        else:
            out[name] = data
    return out


def write_maps(
    folder: str | Path,
    maps: dict[str, np.ndarray],
    std: dict[str, np.ndarray] | None = None,
) -> dict[str, Path]:
    """Write each map as ``<stem>.png`` and ``<stem>.exr`` (stems: ``texture``,
    ``diffuse_albedo``, ``specular_albedo``, ``normals``; encodings in the module table) and
    each standard-deviation map as ``<stem>_std.png`` and ``<stem>_std.exr``.

    maps, std: {map name: (H, W, C) model-space float in [0, 1]} (std: model-space units).
    Returns {map name: its PNG path} (std maps under ``"<name>_std"``), what :func:`write_obj`
    takes.
    """
    folder = Path(folder)
    written: dict[str, Path] = {}
    linear = linear_maps(maps)
    for name, image in maps.items():
        stem = _stem(name)
        write_png(folder / f"{stem}.png", _check_map(name, image))
        write_exr(folder / f"{stem}.exr", linear[name])
        written[name] = folder / f"{stem}.png"
    for name, image in (std or {}).items():
        data = _check_map(name, image)
        if (data < 0).any():
            raise ExportError(f"std map {name}: has negative values (min {data.min()})")
        stem = _stem(name) + "_std"
        rms = np.sqrt(np.mean(np.square(data), axis=-1))
        write_png(folder / f"{stem}.png", np.clip(STD_PNG_SCALE * rms, 0.0, 1.0))
        write_exr(folder / f"{stem}.exr", data)
        written[f"{name}_std"] = folder / f"{stem}.png"
    return written


# ----------------------------------------------------------------------------- OBJ + MTL


def _write_text(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _relative(folder: Path, path: str | Path) -> str:
    return Path(os.path.relpath(Path(path).resolve(), folder.resolve())).as_posix()


def _mtl_lines(files: dict[str, str]) -> list[str]:
    """The lines of ``mesh.mtl`` (materials in the module notes) for the maps' relative paths."""
    lines = [
        "# Relightify reconstruction: reflectance maps (see relightify.reconstruct.export).",
        "# map_Kd  : diffuse albedo, sRGB-encoded colour",
        "# map_Ks  : specular albedo, one channel of linear reflectance",
        "# map_Bump: tangent-space normal map, OpenGL convention (+Y green up), (n + 1) / 2",
        "newmtl relightify_albedo",
        "Ka 0 0 0",
        "Kd 1 1 1",
        "Ks 1 1 1",
        f"Ns {_phong_exponent(SKIN_ROUGHNESS):.1f}",
        "illum 2",
        f"map_Kd {files['diffuse_albedo']}",
        f"map_Ks {files['specular_albedo']}",
        f"map_Bump -bm 1.0 {files['normals']}",
    ]
    if "texture" in files:
        lines += [
            "",
            "# The completed texture: the lit appearance in the photo (observed texels where",
            "# seen, the completion elsewhere), sRGB. Use it with 'usemtl relightify_texture'.",
            "newmtl relightify_texture",
            "Ka 0 0 0",
            "Kd 1 1 1",
            "Ks 0 0 0",
            "illum 1",
            f"map_Kd {files['texture']}",
        ]
    return lines


def _obj_lines(mesh: MeshData) -> list[str]:
    """The lines of ``mesh.obj``: positions, ``vt``, ``vn`` and the faces (one-based)."""
    v = np.asarray(mesh.vertices, np.float64)
    n = np.asarray(mesh.normals, np.float64)
    idx = np.asarray(mesh.faces, np.int64) + 1
    return [
        "# Relightify reconstruction: metres, +Y up, the face looks towards +Z.",
        f"mtllib {MTL_FILE}",
        f"o {mesh.name}",
        *(f"v {x:.7g} {y:.7g} {z:.7g}" for x, y, z in v),
        *(f"vt {a:.7g} {b:.7g}" for a, b in np.asarray(mesh.uv, np.float64)),
        *(f"vn {x:.6g} {y:.6g} {z:.6g}" for x, y, z in n),
        "# usemtl relightify_texture  <- for the lit appearance instead of the albedo",
        "usemtl relightify_albedo",
        "s 1",
        *(f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}" for a, b, c in idx),
    ]


def write_obj(
    folder: str | Path,
    mesh: MeshData,
    map_files: dict[str, str | Path],
) -> tuple[Path, Path]:
    """Write ``mesh.obj`` (positions in metres, ``vt`` with v up as OBJ has it, ``vn``) and
    ``mesh.mtl`` (materials in the module docstring), the maps referenced by paths relative to
    ``folder``.

    map_files: {map name: PNG path}, as :func:`write_maps` returns; needs ``diffuse_albedo``,
    ``specular_albedo`` and ``normals``; ``texture`` adds the ``relightify_texture`` material.
    Returns (obj path, mtl path).
    """
    folder = Path(folder)
    if mesh.uv is None:
        raise ExportError(f"mesh {mesh.name}: has no UVs, so the maps cannot be mapped")
    missing = [n for n in REFLECTANCE if n not in map_files]
    if missing:
        raise ExportError(f"map_files: missing {missing}; have {sorted(map_files)}")
    files = {n: _relative(folder, p) for n, p in map_files.items()}
    for name, rel in files.items():
        if " " in rel:
            raise ExportError(f"map_files[{name!r}] = {rel!r}: MTL paths cannot hold spaces")
    _write_text(folder / MTL_FILE, "\n".join(_mtl_lines(files)) + "\n")
    _write_text(folder / OBJ_FILE, "\n".join(_obj_lines(mesh)) + "\n")
    return folder / OBJ_FILE, folder / MTL_FILE


def _phong_exponent(alpha: float) -> float:
    """Blinn-Phong exponent of about the same lobe width as GGX alpha (2 / alpha^2 - 2)."""
    return max(2.0 / alpha**2 - 2.0, 1.0)


# ----------------------------------------------------------------------------- glTF binary

_GLB_MAGIC, _GLB_JSON, _GLB_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942
_FLOAT, _UINT32 = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_LINEAR, _LINEAR_MIPMAP_LINEAR, _CLAMP = 9729, 9987, 33071


def _png_bytes(image: np.ndarray) -> bytes:
    """An (H, W, C) image in [0, 1] as 8-bit PNG file bytes."""
    import png

    data = np.clip(np.asarray(image, np.float64), 0.0, 1.0)
    h, w, c = data.shape
    rows = np.round(data * 255).astype(np.uint8).reshape(h, w * c)
    buffer = io.BytesIO()
    png.Writer(w, h, greyscale=c == 1, alpha=c == 4, bitdepth=8).write(buffer, rows)
    return buffer.getvalue()


def _pad(data: bytes, fill: bytes = b"\x00") -> bytes:
    return data + fill * (-len(data) % 4)


def write_glb(path: str | Path, mesh: MeshData, maps: dict[str, np.ndarray]) -> Path:
    """Write ``mesh`` with its reflectance maps as one glTF 2.0 binary (``face.glb``).

    maps: model-space maps as :func:`write_maps` takes (``diffuse_albedo``,
    ``specular_albedo``, ``normals``; ``texture`` is not used: glTF has no slot for a baked
    lit appearance). The material (metallic-roughness PBR):

    - ``baseColorTexture`` = diffuse albedo, sRGB-encoded as glTF wants;
    - ``normalTexture`` = the normal map as stored, (n + 1) / 2. glTF's tangent space is
      OpenGL's: +X towards increasing u, +Y towards the top of the image (increasing v here,
      decreasing glTF t), with MikkTSpace tangents and their handedness, so no green flip;
      no TANGENT attribute is written (viewers derive MikkTSpace tangents, as the spec says);
    - ``metallicFactor`` 0; ``roughnessFactor`` = sqrt(SKIN_ROUGHNESS) (glTF's GGX alpha is
      roughness squared; the renderer's alpha is :data:`datagen.scene.SKIN_ROUGHNESS`);
    - specular albedo through ``KHR_materials_specular``: ``specularColorTexture`` = As as grey
      RGB, sRGB-encoded (the texture is sRGB by the extension's definition), and
      ``specularColorFactor`` = 1 / :data:`GLTF_F0_FROM_IOR` (= 25), so the dielectric F0 =
      min(0.04 * 25 * As, 1) = As at normal incidence, which is what As is. glTF adds a
      Schlick Fresnel rise at grazing angles and dims the diffuse lobe by it; the renderer's
      additive BSDF does neither, so grazing highlights differ.

    Texture coordinates are (u, 1 - v) (glTF puts t = 0 at the top of the image). Returns path.
    """
    path = Path(path)
    if mesh.uv is None:
        raise ExportError(f"mesh {mesh.name}: has no UVs, so the maps cannot be mapped")
    m = _require(maps, REFLECTANCE)
    images = [
        m["diffuse_albedo"],
        m["normals"],
        linear_to_srgb(np.repeat(m["specular_albedo"], 3, axis=-1)),
    ]
    blob, views, accessors, image_entries = _glb_buffer(mesh, images)
    document = _glb_document(mesh, len(images), image_entries, accessors, views, len(blob))
    json_chunk = _pad(json.dumps(document, separators=(",", ":")).encode("utf-8"), b" ")
    total = 12 + 8 + len(json_chunk) + 8 + len(blob)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(struct.pack("<III", _GLB_MAGIC, 2, total))
        f.write(struct.pack("<II", len(json_chunk), _GLB_JSON) + json_chunk)
        f.write(struct.pack("<II", len(blob), _GLB_BIN) + blob)
    return path


def _glb_buffer(mesh: MeshData, images: list[np.ndarray]):
    """The binary chunk of ``face.glb``: the vertex attributes, the indices and the images as
    PNG files, each 4-byte aligned -> (bytes, buffer views, accessors, image entries)."""
    positions = np.ascontiguousarray(mesh.vertices, np.float32)
    arrays = [
        (positions, _ARRAY_BUFFER, "VEC3"),
        (np.ascontiguousarray(mesh.normals, np.float32), _ARRAY_BUFFER, "VEC3"),
        (np.stack([mesh.uv[:, 0], 1.0 - mesh.uv[:, 1]], -1).astype(np.float32), _ARRAY_BUFFER,
         "VEC2"),
        (np.ascontiguousarray(mesh.faces, np.uint32).ravel(), _ELEMENT_ARRAY_BUFFER, "SCALAR"),
    ]  # fmt: skip
    blob, views, accessors = b"", [], []
    for array, target, kind in arrays:
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": array.nbytes,
                      "target": target})  # fmt: skip
        blob = _pad(blob + array.tobytes())
        count = len(array)
        accessor = {"bufferView": len(views) - 1, "componentType": _FLOAT, "count": count,
                    "type": kind}  # fmt: skip
        if kind == "SCALAR":
            accessor["componentType"] = _UINT32
        if array is positions:
            accessor["min"] = positions.min(0).tolist()
            accessor["max"] = positions.max(0).tolist()
        accessors.append(accessor)
    image_entries = []
    for image in images:
        data = _png_bytes(image)
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
        blob = _pad(blob + data)
        image_entries.append({"bufferView": len(views) - 1, "mimeType": "image/png"})
    return blob, views, accessors, image_entries


def _glb_material() -> dict:
    """The skin material of ``face.glb`` (:func:`write_glb`): textures 0, 1 and 2 are the
    diffuse albedo, the normals and the specular albedo."""
    return {
        "name": "relightify_skin",
        "pbrMetallicRoughness": {
            "baseColorTexture": {"index": 0},
            "metallicFactor": 0.0,
            "roughnessFactor": float(np.sqrt(SKIN_ROUGHNESS)),
        },
        "normalTexture": {"index": 1, "scale": 1.0},
        "extensions": {
            "KHR_materials_specular": {
                "specularFactor": 1.0,
                "specularColorFactor": [1.0 / GLTF_F0_FROM_IOR] * 3,
                "specularColorTexture": {"index": 2},
            }
        },
    }


def _glb_document(mesh: MeshData, n_images: int, image_entries: list, accessors: list,
                  views: list, byte_length: int) -> dict:  # fmt: skip
    """The JSON chunk of ``face.glb``: one node of one mesh, its material, textures and
    sampler, and the accessors and buffer views of :func:`_glb_buffer`."""
    return {
        "asset": {"version": "2.0", "generator": "relightify.reconstruct.export"},
        "extensionsUsed": ["KHR_materials_specular"],
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": mesh.name}],
        "meshes": [{"name": mesh.name, "primitives": [{
            "attributes": {"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 2},
            "indices": 3, "material": 0, "mode": 4}]}],
        "materials": [_glb_material()],
        "textures": [{"source": i, "sampler": 0} for i in range(n_images)],
        "samplers": [{"magFilter": _LINEAR, "minFilter": _LINEAR_MIPMAP_LINEAR,
                      "wrapS": _CLAMP, "wrapT": _CLAMP}],
        "images": image_entries,
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": byte_length}],
    }  # fmt: skip


# ----------------------------------------------------------------------------- Mitsuba scene


def _default_camera(mesh: MeshData, width: int, height: int) -> Camera:
    """Looking at the mesh's bounding-box centre along -Z from far enough to frame it."""
    lo, hi = mesh.vertices.min(0).astype(np.float64), mesh.vertices.max(0).astype(np.float64)
    centre, radius = (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2)
    fov = 20.0
    distance = 1.1 * radius / np.sin(np.radians(fov) / 2)
    eye = (centre[0], centre[1], centre[2] + distance)
    return Camera.look_at(eye, tuple(centre), fov_x_deg=fov, width=width, height=height)


def _bitmap_xml(name: str, filename: str) -> str:
    return (
        f'<texture type="bitmap" name="{name}">'
        f'<string name="filename" value={quoteattr(filename)}/>'
        '<boolean name="raw" value="true"/>'
        '<string name="filter_type" value="bilinear"/></texture>'
    )


def _vec(values) -> str:
    return ", ".join(f"{float(x):.9g}" for x in values)


def write_scene_xml(
    folder: str | Path,
    mesh: MeshData,
    maps: dict[str, np.ndarray],
    envmap_path: str | Path,
    *,
    mesh_file: str | Path = OBJ_FILE,
    camera: Camera | None = None,
    spp: int = 64,
    max_depth: int = 4,
    roughness: float = SKIN_ROUGHNESS,
) -> Path:
    """Write ``scene.xml``: a Mitsuba 3 scene of the reconstruction under ``envmap_path``.

    The BSDF is :func:`datagen.scene.skin_bsdf`'s: a ``normalmap`` around a ``blendbsdf``
    (weight 1/2) of ``diffuse`` (reflectance 2 Ad) and ``roughconductor`` (GGX, alpha
    ``roughness``, ``material="none"``, specular reflectance 2 As). XML cannot scale a bitmap,
    so the scene gets its own maps beside it, already in that form (linear, EXR, dilated past
    the UV islands as the renderer does): ``scene_diffuse_x2.exr`` (2 Ad),
    ``scene_specular_x2.exr`` (2 As, grey RGB) and ``scene_normals_mitsuba.exr`` (the normals
    in Mitsuba's shading frame, green flipped on mirrored UV islands:
    :func:`datagen.uv_bake.to_mitsuba_tangent_space`, encoded (n + 1) / 2; this needs ``mesh``).
    The light is ``scene_envmap.exr``: the map of ``envmap_path`` normalised to mean radiance 1
    (as the training renders) and resampled to Mitsuba's envmap rows
    (:func:`envmaps.latlong.to_mitsuba_rows`); a comment names the source. Every path in the
    XML is relative to ``folder`` (Mitsuba resolves it against the XML file's folder), so the
    folder can be moved as a whole.

    mesh_file: the mesh Mitsuba loads (an OBJ, e.g. the one :func:`write_obj` wrote; Mitsuba
    reads its ``vt`` with v up like the renderer's meshes). camera: the sensor (pose, field of
    view, principal point, image size), by default one looking at the mesh along -Z at
    512 x 512. Render it with ``mi.render(mi.load_file("scene.xml"))``. Returns the XML path.
    """
    folder = Path(folder)
    m = _require(maps, REFLECTANCE)
    if mesh.uv is None:
        raise ExportError(f"mesh {mesh.name}: has no UVs, so the maps cannot be mapped")
    _write_scene_maps(folder, mesh, m, envmap_path)
    camera = camera or _default_camera(mesh, 512, 512)
    mesh_rel = _relative(folder, folder / mesh_file)
    xml = f"""<?xml version="1.0" encoding="utf-8"?>
<!-- Relightify reconstruction (relightify.reconstruct.export.write_scene_xml).
     Environment: {Path(envmap_path).name}, normalised to mean radiance 1.
     Render: mi.render(mi.load_file("{SCENE_FILE}")); paths are relative to this file. -->
<scene version="3.0.0">
    <integrator type="path">
        <integer name="max_depth" value="{int(max_depth)}"/>
        <boolean name="hide_emitters" value="false"/>
    </integrator>
{_sensor_xml(camera, spp)}
    <emitter type="envmap">
        <string name="filename" value="scene_envmap.exr"/>
        <float name="scale" value="1"/>
    </emitter>
{_shape_xml(mesh_rel, roughness)}
</scene>
"""
    _write_text(folder / SCENE_FILE, xml)
    return folder / SCENE_FILE


def _write_scene_maps(folder: Path, mesh: MeshData, maps: dict[str, np.ndarray], envmap_path):
    """The maps and the environment map that ``scene.xml`` loads, beside it."""
    for name, image in _scene_textures(mesh, linear_maps(maps)).items():
        write_exr(folder / name, image.astype(np.float32))
    envmap = to_mitsuba_rows(normalise_exposure(read_envmap(envmap_path)))
    write_envmap(folder / "scene_envmap.exr", envmap, half=False)


def _scene_textures(mesh: MeshData, linear: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The maps of ``scene.xml`` in the form its BSDF takes (:func:`write_scene_xml`), from the
    linear maps (:func:`linear_maps`): {file name: image}."""
    rasters: dict[tuple[int, int], UVRaster] = {}

    def raster_of(name: str) -> UVRaster:
        shape = linear[name].shape[:2]
        if shape not in rasters:
            rasters[shape] = rasterize_uv(mesh, shape)
        return rasters[shape]

    nr = raster_of("normals")
    return {
        "scene_diffuse_x2.exr": dilate_to_uncovered(
            2.0 * linear["diffuse_albedo"], raster_of("diffuse_albedo").covered
        ),
        "scene_specular_x2.exr": dilate_to_uncovered(
            np.repeat(2.0 * linear["specular_albedo"], 3, axis=-1),
            raster_of("specular_albedo").covered,
        ),
        "scene_normals_mitsuba.exr": dilate_to_uncovered(
            (to_mitsuba_tangent_space(linear["normals"], nr) + 1.0) * 0.5, nr.covered
        ),
    }


def _sensor_xml(camera: Camera, spp: int) -> str:
    """The ``<sensor>`` element of ``scene.xml``: the camera's pose, field of view, principal
    point and image size, and ``spp`` samples per pixel."""
    K, R = np.asarray(camera.K, np.float64), np.asarray(camera.R, np.float64)
    centre = camera.centre
    # As datagen.camera.Camera.sensor: offsets as fractions of the image size.
    offset_x = (camera.width / 2 - K[0, 2]) / camera.width
    offset_y = (camera.height / 2 - K[1, 2]) / camera.height
    return f"""    <sensor type="perspective">
        <string name="fov_axis" value="x"/>
        <float name="fov" value="{camera.fov_x_deg:.9g}"/>
        <float name="principal_point_offset_x" value="{offset_x:.9g}"/>
        <float name="principal_point_offset_y" value="{offset_y:.9g}"/>
        <float name="near_clip" value="0.001"/>
        <float name="far_clip" value="1000"/>
        <transform name="to_world">
            <lookat origin="{_vec(centre)}" target="{_vec(centre + R[2])}" up="{_vec(-R[1])}"/>
        </transform>
        <film type="hdrfilm">
            <integer name="width" value="{int(camera.width)}"/>
            <integer name="height" value="{int(camera.height)}"/>
            <string name="pixel_format" value="rgb"/>
            <rfilter type="box"/>
        </film>
        <sampler type="independent">
            <integer name="sample_count" value="{int(spp)}"/>
        </sampler>
    </sensor>"""


def _shape_xml(mesh_rel: str, roughness: float) -> str:
    """The ``<shape>`` element of ``scene.xml``: the mesh file and the skin BSDF on the
    scene's maps."""
    return f"""    <shape type="obj">
        <string name="filename" value={quoteattr(mesh_rel)}/>
        <bsdf type="normalmap">
            {_bitmap_xml("normalmap", "scene_normals_mitsuba.exr")}
            <bsdf type="blendbsdf">
                <float name="weight" value="0.5"/>
                <bsdf type="diffuse">
                    {_bitmap_xml("reflectance", "scene_diffuse_x2.exr")}
                </bsdf>
                <bsdf type="roughconductor">
                    <string name="material" value="none"/>
                    <string name="distribution" value="ggx"/>
                    <float name="alpha" value="{float(roughness):.9g}"/>
                    {_bitmap_xml("specular_reflectance", "scene_specular_x2.exr")}
                </bsdf>
            </bsdf>
        </bsdf>
    </shape>"""


def write_all(
    folder: str | Path,
    mesh: MeshData,
    maps: dict[str, np.ndarray],
    std: dict[str, np.ndarray] | None = None,
    *,
    known_mask: np.ndarray | None = None,
    camera: Camera | None = None,
    envmap_path: str | Path = DEFAULT_SCENE_ENVMAP,
    spp: int = 64,
) -> list[str]:
    """Everything this module writes, into ``folder``: :func:`write_maps`, ``known_mask.png``
    (when ``known_mask``, (H, W) bool, is given: 255 where the photo saw the texel),
    :func:`write_obj`, ``face.glb`` (:func:`write_glb`) and :func:`write_scene_xml` (with
    ``camera``, ``envmap_path`` and ``spp``). Returns the names of the files written, relative
    to ``folder``, sorted."""
    folder = Path(folder)
    files = write_maps(folder, maps, std)
    written = [folder / f"{p.stem}.{ext}" for p in files.values() for ext in ("png", "exr")]
    if known_mask is not None:
        write_png(folder / "known_mask.png", np.asarray(known_mask, bool).astype(np.float32))
        written.append(folder / "known_mask.png")
    written += write_obj(folder, mesh, files)
    written.append(write_glb(folder / GLB_FILE, mesh, maps))
    xml = write_scene_xml(folder, mesh, maps, envmap_path, camera=camera, spp=spp)
    written += [xml, *(folder / f for f in SCENE_TEXTURES)]
    return sorted(_relative(folder, p) for p in written)
