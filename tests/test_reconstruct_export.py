"""relightify.reconstruct.export: maps, OBJ/MTL, GLB and scene.xml read back by other readers."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import trimesh

from datagen.camera import Camera, render_camera
from datagen.face_model import FaceModel
from datagen.scene import SKIN_ROUGHNESS
from datagen.uv_bake import SkinMaps
from envmaps.io import read_envmap
from envmaps.latlong import normalise_exposure
from mitsuba_backend import load_mitsuba
from relightify.reconstruct.export import (
    STD_PNG_SCALE,
    write_all,
    write_glb,
    write_maps,
    write_obj,
    write_scene_xml,
)
from uvmaps.image_io import read_exr, read_png

ENVMAP = Path(__file__).resolve().parents[1] / "envmaps" / "studio_3point.exr"
RES = 16


def _srgb_decode(x: np.ndarray) -> np.ndarray:
    # Written out here rather than imported, so that the test does not share the code it checks.
    x = np.asarray(x, np.float64)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


@pytest.fixture(scope="module")
def mesh():
    return FaceModel.default().mesh()


@pytest.fixture(scope="module")
def maps():
    rng = np.random.default_rng(0)
    n = rng.normal(size=(RES, RES, 3)) * 0.2 + [0.0, 0.0, 1.0]
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return {
        "texture": rng.uniform(size=(RES, RES, 3)).astype(np.float32),
        "diffuse_albedo": rng.uniform(0.2, 0.8, size=(RES, RES, 3)).astype(np.float32),
        "specular_albedo": rng.uniform(0.0, 0.3, size=(RES, RES, 1)).astype(np.float32),
        "normals": ((n + 1) / 2).astype(np.float32),
    }


@pytest.fixture(scope="module")
def std():
    rng = np.random.default_rng(1)
    return {
        "diffuse_albedo": rng.uniform(0, 0.2, size=(RES, RES, 3)).astype(np.float32),
        "specular_albedo": rng.uniform(0, 0.2, size=(RES, RES, 1)).astype(np.float32),
    }


@pytest.fixture(scope="module")
def exported(tmp_path_factory, mesh, maps, std):
    folder = tmp_path_factory.mktemp("export")
    files = write_maps(folder, maps, std)
    write_obj(folder, mesh, files)
    write_glb(folder / "face.glb", mesh, maps)
    return folder, files


def test_maps_read_back_within_quantisation(exported, maps, std):
    folder, files = exported
    assert set(files) == {*maps, "diffuse_albedo_std", "specular_albedo_std"}
    for name, image in maps.items():
        png = read_png(folder / f"{name}.png")
        assert png.shape == image.shape
        np.testing.assert_allclose(png, image, atol=0.5 / 255 + 1e-6)
        exr = read_exr(folder / f"{name}.exr")
        if name in ("texture", "diffuse_albedo"):
            want = _srgb_decode(image)
        elif name == "normals":
            n = image * 2.0 - 1.0
            want = n / np.linalg.norm(n, axis=-1, keepdims=True)
        else:
            want = image
        np.testing.assert_allclose(exr, want, atol=1e-5)
    for name, image in std.items():
        np.testing.assert_allclose(read_exr(folder / f"{name}_std.exr"), image, atol=1e-7)
        want = np.clip(STD_PNG_SCALE * np.sqrt((image**2).mean(-1, keepdims=True)), 0, 1)
        np.testing.assert_allclose(read_png(folder / f"{name}_std.png"), want, atol=0.5 / 255)


def test_normals_exr_are_unit_vectors(exported):
    n = read_exr(exported[0] / "normals.exr")
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)


def test_mtl_references_existing_files(exported):
    folder, _ = exported
    obj = (folder / "mesh.obj").read_text()
    assert "mtllib mesh.mtl" in obj and "usemtl relightify_albedo" in obj
    mtl = (folder / "mesh.mtl").read_text()
    keys = {}
    material = None
    for line in mtl.splitlines():
        words = line.split()
        if not words or words[0].startswith("#"):
            continue
        if words[0] == "newmtl":
            material = words[1]
        elif words[0].startswith("map_"):
            keys[(material, words[0])] = words[-1]
    assert keys == {
        ("relightify_albedo", "map_Kd"): "diffuse_albedo.png",
        ("relightify_albedo", "map_Ks"): "specular_albedo.png",
        ("relightify_albedo", "map_Bump"): "normals.png",
        ("relightify_texture", "map_Kd"): "texture.png",
    }
    for file in keys.values():
        assert (folder / file).is_file()


def test_obj_round_trips_through_trimesh(exported, mesh):
    folder, _ = exported
    loaded = trimesh.load(folder / "mesh.obj", process=False, maintain_order=True)
    assert len(loaded.vertices) == len(mesh.vertices)
    assert len(loaded.faces) == len(mesh.faces)
    np.testing.assert_allclose(loaded.vertices, mesh.vertices, atol=1e-6)
    np.testing.assert_allclose(loaded.visual.uv, mesh.uv, atol=1e-6)
    np.testing.assert_array_equal(loaded.faces, mesh.faces)
    image = np.asarray(loaded.visual.material.image)
    assert image.shape[:2] == (RES, RES)  # trimesh found map_Kd


def test_glb_round_trips_through_trimesh(exported, mesh):
    folder, _ = exported
    scene = trimesh.load(folder / "face.glb", process=False)
    (loaded,) = scene.geometry.values()
    assert len(loaded.vertices) == len(mesh.vertices)
    np.testing.assert_allclose(loaded.vertices, mesh.vertices, atol=1e-6)
    # trimesh flips glTF's t back to v up.
    np.testing.assert_allclose(loaded.visual.uv, mesh.uv, atol=1e-6)
    np.testing.assert_array_equal(loaded.faces, mesh.faces)


def test_glb_reads_with_pygltflib(exported, mesh, maps):
    pygltflib = pytest.importorskip("pygltflib")
    import io

    import png

    folder, _ = exported
    gltf = pygltflib.GLTF2().load(str(folder / "face.glb"))
    blob = gltf.binary_blob()

    def accessor_data(index: int, dtype, width: int) -> np.ndarray:
        acc = gltf.accessors[index]
        view = gltf.bufferViews[acc.bufferView]
        start = view.byteOffset + (acc.byteOffset or 0)
        raw = np.frombuffer(blob, dtype=dtype, count=acc.count * width, offset=start)
        return raw.reshape(acc.count, width) if width > 1 else raw

    prim = gltf.meshes[0].primitives[0]
    positions = accessor_data(prim.attributes.POSITION, np.float32, 3)
    texcoord = accessor_data(prim.attributes.TEXCOORD_0, np.float32, 2)
    indices = accessor_data(prim.indices, np.uint32, 1)
    assert len(positions) == len(mesh.vertices)
    np.testing.assert_allclose(positions, mesh.vertices, atol=1e-7)
    # glTF's t = 0 is the top of the image: t = 1 - v.
    np.testing.assert_allclose(texcoord[:, 0], mesh.uv[:, 0], atol=1e-7)
    np.testing.assert_allclose(texcoord[:, 1], 1.0 - mesh.uv[:, 1], atol=1e-7)
    np.testing.assert_array_equal(indices.reshape(-1, 3), mesh.faces)
    acc = gltf.accessors[prim.attributes.POSITION]
    np.testing.assert_allclose(acc.min, mesh.vertices.min(0), atol=1e-7)

    mat = gltf.materials[prim.material]
    pbr = mat.pbrMetallicRoughness
    assert pbr.metallicFactor == 0.0
    assert pbr.roughnessFactor**2 == pytest.approx(SKIN_ROUGHNESS)
    spec = mat.extensions["KHR_materials_specular"]
    assert "KHR_materials_specular" in gltf.extensionsUsed

    def texture_image(index: int) -> np.ndarray:
        image = gltf.images[gltf.textures[index].source]
        view = gltf.bufferViews[image.bufferView]
        data = blob[view.byteOffset : view.byteOffset + view.byteLength]
        w, h, rows, info = png.Reader(file=io.BytesIO(data)).asDirect()
        return np.vstack(list(rows)).reshape(h, w, info["planes"]) / 255.0

    base = texture_image(pbr.baseColorTexture.index)
    np.testing.assert_allclose(base, maps["diffuse_albedo"], atol=0.5 / 255 + 1e-6)
    normal = texture_image(mat.normalTexture.index)
    np.testing.assert_allclose(normal, maps["normals"], atol=0.5 / 255 + 1e-6)
    # The dielectric F0 the extension defines: 0.04 * specularColorFactor * decoded texture.
    colour = _srgb_decode(texture_image(spec["specularColorTexture"]["index"]))
    f0 = np.minimum(0.04 * np.asarray(spec["specularColorFactor"]) * colour, 1.0)
    f0 *= spec.get("specularFactor", 1.0)
    want = np.repeat(maps["specular_albedo"], 3, -1)
    np.testing.assert_allclose(f0, want, atol=0.01)


@pytest.fixture(scope="module")
def scene_folder(tmp_path_factory, mesh, maps):
    folder = tmp_path_factory.mktemp("scene")
    write_obj(folder, mesh, write_maps(folder, maps))
    camera = Camera.look_at((0.0, 0.0, 0.6), (0.0, -0.01, 0.0), fov_x_deg=30.0, width=32, height=32)
    write_scene_xml(folder, mesh, maps, ENVMAP, camera=camera, spp=16)
    return folder, camera


def test_scene_xml_loads_and_renders(scene_folder):
    mi = load_mitsuba()
    folder, _ = scene_folder
    text = (folder / "scene.xml").read_text()
    for file in re.findall(r'name="filename" value="([^"]+)"', text):
        assert not Path(file).is_absolute() and (folder / file).is_file(), file
    image = np.asarray(mi.render(mi.load_file(str(folder / "scene.xml")), seed=0))[..., :3]
    assert image.shape == (32, 32, 3)
    assert np.isfinite(image).all()
    assert image.mean() > 0.01


def test_scene_xml_renders_like_the_camera_renderer(scene_folder, mesh, maps):
    """The XML scene against datagen's own renderer of the same face, light and camera."""
    mi = load_mitsuba()
    folder, camera = scene_folder
    xml = np.asarray(mi.render(mi.load_file(str(folder / "scene.xml")), seed=1, spp=64))[..., :3]
    n = maps["normals"] * 2 - 1
    reference = render_camera(
        mesh,
        SkinMaps(
            _srgb_decode(maps["diffuse_albedo"]).astype(np.float32),
            maps["specular_albedo"],
            (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(np.float32),
        ),
        normalise_exposure(read_envmap(ENVMAP)),
        camera,
        spp=64,
        seed=2,
    ).image
    # Same scene, independent samples: close on average and pixel by pixel up to noise.
    np.testing.assert_allclose(xml.mean((0, 1)), reference.mean((0, 1)), rtol=0.02)
    assert np.abs(xml - reference).mean() < 0.08 * reference.mean()


def test_scene_xml_keeps_the_texture_upright(tmp_path, mesh):
    """Top half of the albedo bright, bottom half dark: the forehead (v near 1, top of the
    layout) renders brighter than the chin. Catches a v flip in the OBJ or the bitmaps."""
    mi = load_mitsuba()
    albedo = np.full((RES, RES, 3), 0.1, np.float32)
    albedo[: RES // 2] = 0.9
    maps = {
        "diffuse_albedo": albedo,
        "specular_albedo": np.zeros((RES, RES, 1), np.float32),
        "normals": np.full((RES, RES, 3), [0.5, 0.5, 1.0], np.float32),
    }
    write_obj(tmp_path, mesh, write_maps(tmp_path, maps))
    camera = Camera.look_at((0.0, 0.0, 0.6), (0.0, -0.01, 0.0), fov_x_deg=30.0, width=32, height=32)
    write_scene_xml(tmp_path, mesh, maps, ENVMAP, camera=camera, spp=8)
    image = np.asarray(mi.render(mi.load_file(str(tmp_path / "scene.xml"))))[..., :3]
    assert image[:12].mean() > 1.5 * image[20:].mean()


def test_write_all_lists_the_files_it_writes(tmp_path, mesh, maps, std):
    known = np.zeros((RES, RES), bool)
    known[:4] = True
    camera = Camera.look_at((0.0, 0.0, 0.6), fov_x_deg=30.0, width=8, height=8)
    files = write_all(tmp_path, mesh, maps, std, known_mask=known, camera=camera, spp=1)
    on_disk = sorted(p.name for p in tmp_path.iterdir())
    assert files == on_disk
    assert {"mesh.obj", "mesh.mtl", "face.glb", "scene.xml", "known_mask.png"} <= set(files)
    assert {"normals.exr", "diffuse_albedo_std.png", "specular_albedo_std.exr"} <= set(files)
    np.testing.assert_array_equal(read_png(tmp_path / "known_mask.png")[..., 0], known)
