"""Write the default set of lat-long environment maps, a contact sheet and a README.

    python -m envmaps.generate --out envmaps/ [--res 256] [--seed 0]
    python -m envmaps.generate --random 200 --out data/train_envmaps   # random training maps

Kinds (each map's kind begins its file name): ``sunsky`` (Mitsuba's Hosek-Wilkie sun and sky,
baked with the sun splatted to conserve its power), ``overcast`` (CIE standard overcast sky),
``studio`` (softboxes on a dark room) and ``interior_warm`` / ``interior_cool`` (procedural
rooms with tungsten lamps, fluorescent panels and windows). The same seed and config give the
same bytes. Maps are float16 EXR with ZIP compression, (res / 2, res, 3), linear sRGB radiance
in each source's own units (normalise with :func:`envmaps.latlong.normalise_exposure`).
"""

from __future__ import annotations

import dataclasses
import json
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envmaps.io import write_envmap
from envmaps.latlong import mean_radiance
from envmaps.sources import AreaLight, PointLamp, Room, Softbox, interior, overcast_sky, studio
from envmaps.sunsky import bake_sunsky
from uvmaps.conventions import linear_to_srgb, luminance
from uvmaps.figures import image_grid
from uvmaps.image_io import atomic_path

__all__ = [
    "GenerateConfig",
    "MapRecord",
    "MapSpec",
    "default_specs",
    "generate",
    "main",
    "random_specs",
]


@dataclass(frozen=True)
class GenerateConfig:
    """Options of ``python -m envmaps.generate``."""

    out: Path = Path("envmaps")
    """Folder for the maps, contact_sheet.png and README.md (created if missing)."""
    res: int = 256
    """Map width in texels (a multiple of 4); maps are res x res/2."""
    seed: int = 0
    """Seed of the procedural interiors (each map draws from its own stream)."""
    contact_sheet: bool = True
    """Also write contact_sheet.png (tone-mapped thumbnails)."""
    readme: bool = True
    """Also write README.md (the table of maps and how to add your own)."""
    random: int = 0
    """Write this many maps drawn at random from the four kinds instead of the default set
    (:func:`random_specs`: lighting for ``datagen.render_uv --train-envmaps``, which uses them
    for training only, so that the held-out maps stay unseen)."""


@dataclass(frozen=True)
class MapSpec:
    """One map of the default set: its file stem, kind, parameters and how to build it."""

    name: str
    kind: str
    params: dict
    build: Callable[[int, np.random.Generator], tuple[np.ndarray, dict]]
    """(height, rng) -> (map, extra parameters for the README)."""
    sun_elevation: float | None = None


@dataclass(frozen=True)
class MapRecord:
    """A written map: file name, kind, parameters and statistics (luminance radiance)."""

    file: str
    kind: str
    params: dict
    mean_radiance: float
    max_value: float
    sun_elevation: float | None


# --------------------------------------------------------------------------------------------
# The default set


_SUNSKIES = (  # elevation, azimuth (degrees), turbidity
    (5, 250, 3),
    (5, 70, 6),
    (15, 300, 2),
    (15, 150, 8),
    (30, 120, 3),
    (30, 200, 5),
    (50, 45, 4),
    (70, 160, 2),
)
_OVERCASTS = (  # zenith radiance, colour temperature, ground albedo
    (1.0, 6500.0, 0.2),
    (1.6, 7500.0, 0.1),
    (0.7, 6000.0, 0.3),
)


def _sunsky_spec(elevation: int, azimuth: int, turbidity: int) -> MapSpec:
    def build(h: int, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
        envmap, info = bake_sunsky(h, elevation, azimuth, turbidity, albedo=0.2)
        return envmap, {"sun_power_Y": float(luminance(np.array(info.sun_power)))}

    return MapSpec(
        name=f"sunsky_elev{elevation:02d}_az{azimuth:03d}_t{turbidity}",
        kind="sunsky",
        params={"elevation": elevation, "azimuth": azimuth, "turbidity": turbidity, "albedo": 0.2},
        build=build,
        sun_elevation=float(elevation),
    )


def _overcast_spec(index: int, zenith: float, kelvin: float, albedo: float) -> MapSpec:
    return MapSpec(
        name=f"overcast_{index:02d}",
        kind="overcast",
        params={"zenith": zenith, "kelvin": kelvin, "ground_albedo": albedo},
        build=lambda h, rng: (overcast_sky(h, zenith, kelvin, albedo), {}),
    )


_STUDIOS: dict[str, tuple[Softbox, ...]] = {
    "studio_3point": (
        Softbox(35, -40, 40, 55, 1.0, 5600, name="key"),
        Softbox(10, 50, 55, 50, 0.25, 5600, name="fill"),
        Softbox(30, 160, 14, 55, 0.8, 5600, name="rim"),
    ),
    "studio_2point_tungsten": (
        Softbox(40, 35, 35, 45, 1.0, 3200, name="key"),
        Softbox(0, -60, 60, 60, 0.15, 3200, name="fill reflector"),
    ),
    "studio_clamshell": (
        Softbox(45, 0, 50, 30, 1.0, 5600, name="top"),
        Softbox(-25, 0, 50, 20, 0.35, 5600, name="bottom reflector"),
        Softbox(15, 130, 12, 60, 0.6, 5600, name="rim left"),
        Softbox(15, -130, 12, 60, 0.6, 5600, name="rim right"),
    ),
    "studio_rembrandt": (
        Softbox(45, 50, 25, 25, 1.0, 5000, name="key"),
        Softbox(5, -70, 40, 40, 0.08, 5000, name="fill"),
    ),
    "studio_4point_mixed": (
        Softbox(30, -35, 40, 50, 1.0, 5600, name="key"),
        Softbox(5, 55, 50, 45, 0.3, 4300, name="fill"),
        Softbox(25, 150, 15, 50, 0.9, 3200, name="rim"),
        Softbox(75, 180, 30, 20, 0.5, 6500, name="hair"),
    ),
}


def _studio_spec(name: str, boxes: tuple[Softbox, ...]) -> MapSpec:
    params = {
        "lights": [
            f"{b.name} el{b.elevation:g} az{b.azimuth:g} {b.width:g}x{b.height:g}deg "
            f"L{b.radiance:g} {b.kelvin:g}K"
            for b in boxes
        ]
    }
    return MapSpec(name, "studio", params, lambda h, rng: (studio(h, list(boxes)), {}))


def _jitter(rng: np.random.Generator, value: float, spread: float) -> float:
    return float(value + rng.uniform(-spread, spread))


def _warm_room(variant: int, rng: np.random.Generator) -> Room:
    sx, sy, sz = _jitter(rng, 5.0, 1.0), _jitter(rng, 2.7, 0.2), _jitter(rng, 5.5, 1.5)
    eye = (_jitter(rng, 0.0, 0.6), _jitter(rng, 1.55, 0.1), _jitter(rng, 0.0, 0.8))
    kelvin = [float(rng.uniform(2700, 3000)) for _ in range(3)]
    table = (_jitter(rng, -sx / 2 + 0.6, 0.1), _jitter(rng, 1.0, 0.2), _jitter(rng, 1.0, 1.0))
    floor_lamp = (_jitter(rng, sx / 2 - 0.6, 0.1), 1.6, _jitter(rng, -1.0, 1.0))
    pendant = (_jitter(rng, 0.5, 0.5), sy - 0.55, _jitter(rng, 1.5, 0.5))
    if variant == 1:  # evening living room, dusk outside
        lamps = (PointLamp(table, 12.0, kelvin[0]), PointLamp(floor_lamp, 18.0, kelvin[1], 0.18))
        areas = (AreaLight("z-", (_jitter(rng, 0.0, 0.8), 1.5), (1.6, 1.3), 0.04, 12000, True),)
        return Room((sx, sy, sz), eye, lamps=lamps, areas=areas)
    if variant == 2:  # daytime, a window and a reading lamp
        lamps = (PointLamp(table, 10.0, kelvin[0]),)
        areas = (AreaLight("x+", (_jitter(rng, 0.0, 1.0), 1.45), (1.8, 1.5), 1.2, 6500, True),)
        return Room(
            (sx, sy, sz), eye, wall_albedo=(0.7, 0.62, 0.5), lamps=lamps, areas=areas, noise=0.1
        )
    # dark wood panelling, three warm lamps, curtains drawn
    lamps = (
        PointLamp(table, 10.0, kelvin[0]),
        PointLamp(floor_lamp, 14.0, kelvin[1], 0.16),
        PointLamp(pendant, 16.0, kelvin[2], 0.2),
    )
    return Room(
        (sx, sy, sz),
        eye,
        wall_albedo=(0.32, 0.19, 0.1),
        floor_albedo=(0.25, 0.14, 0.07),
        ceiling_albedo=(0.6, 0.52, 0.42),
        lamps=lamps,
        noise=0.2,
    )


def _panels(rng: np.random.Generator, sx: float, sz: float, n: int, radiance: float, kelvin):
    xs = np.linspace(-sx / 4, sx / 4, 2)
    zs = np.linspace(-sz / 3, sz / 3, max(n // 2, 1))
    return tuple(
        AreaLight("ceiling", (float(x), float(z)), (0.6, 1.2), radiance, kelvin)
        for x in xs
        for z in zs
    )[:n]


def _cool_room(variant: int, rng: np.random.Generator) -> Room:
    sx, sy, sz = _jitter(rng, 6.0, 1.0), _jitter(rng, 2.9, 0.2), _jitter(rng, 7.0, 1.5)
    eye = (_jitter(rng, 0.0, 0.8), _jitter(rng, 1.6, 0.1), _jitter(rng, 0.0, 1.0))
    grey = dict(
        wall_albedo=(0.55, 0.57, 0.6),
        floor_albedo=(0.22, 0.23, 0.25),
        ceiling_albedo=(0.8, 0.8, 0.8),
        plank_width=0.0,
        noise=0.08,
    )
    if variant == 1:  # office: ceiling panels, a window wall
        kelvin = float(rng.uniform(5000, 5500))
        areas = (
            *_panels(rng, sx, sz, 4, 4.0, kelvin),
            AreaLight("x-", (_jitter(rng, 0.0, 1.0), 1.5), (2.4, 1.4), 1.0, 6500, True),
        )
        return Room((sx, sy, sz), eye, areas=areas, **grey)
    if variant == 2:  # windowless lab, daylight-white panels
        kelvin = float(rng.uniform(6000, 6500))
        grey.update(wall_albedo=(0.75, 0.76, 0.78), floor_albedo=(0.5, 0.5, 0.52))
        return Room((sx, sy, sz), eye, areas=_panels(rng, sx, sz, 6, 4.0, kelvin), **grey)
    # atrium: two large windows and cool panels
    kelvin = float(rng.uniform(5000, 6000))
    areas = (
        *_panels(rng, sx, sz, 2, 3.0, kelvin),
        AreaLight("x-", (_jitter(rng, 0.0, 0.5), 1.6), (3.0, 2.0), 1.8, 7000, True),
        AreaLight("z+", (_jitter(rng, 0.0, 0.5), 1.6), (3.0, 2.0), 1.8, 7000, True),
    )
    return Room((sx, sy, sz), eye, areas=areas, **grey)


def _interior_spec(tone: str, variant: int) -> MapSpec:
    make_room = _warm_room if tone == "warm" else _cool_room
    description = {
        ("warm", 1): "evening living room, 2 tungsten lamps, dusk window",
        ("warm", 2): "daytime room, window + reading lamp",
        ("warm", 3): "wood panelling, 3 tungsten lamps",
        ("cool", 1): "office, 4 fluorescent panels + window",
        ("cool", 2): "windowless lab, 6 daylight panels",
        ("cool", 3): "atrium, 2 large windows + panels",
    }[(tone, variant)]

    def build(h: int, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
        return interior(h, make_room(variant, rng), rng), {}

    return MapSpec(
        f"interior_{tone}_{variant:02d}", f"interior_{tone}", {"room": description}, build
    )


def default_specs() -> list[MapSpec]:
    """The shipped set: 8 sun-and-sky, 3 overcast, 5 studio and 6 interior maps."""
    specs = [_sunsky_spec(*s) for s in _SUNSKIES]
    specs += [_overcast_spec(i + 1, *o) for i, o in enumerate(_OVERCASTS)]
    specs += [_studio_spec(name, boxes) for name, boxes in _STUDIOS.items()]
    specs += [_interior_spec(tone, v) for tone in ("warm", "cool") for v in (1, 2, 3)]
    return specs


_RANDOM_KINDS = ("sunsky", "overcast", "studio", "interior")
_RANDOM_STREAM = 0x52414E44  # "RAND": the parameters' stream, apart from the maps' own streams


def _random_studio(index: int, rng: np.random.Generator) -> MapSpec:
    """1-4 softboxes: a key light in front and up to three others anywhere around."""
    kelvin = float(rng.choice([3200.0, 4300.0, 5000.0, 5600.0, 6500.0]))
    boxes = [Softbox(round(rng.uniform(0, 60)), round(rng.uniform(-75, 75)),
                     round(rng.uniform(15, 60)), round(rng.uniform(15, 60)), 1.0, kelvin,
                     name="key")]  # fmt: skip
    for j in range(int(rng.integers(0, 4))):
        boxes.append(Softbox(
            round(rng.uniform(-30, 80)), round(rng.uniform(-180, 180)),
            round(rng.uniform(10, 60)), round(rng.uniform(10, 60)),
            round(float(rng.uniform(0.05, 1.0)), 2),
            float(rng.choice([kelvin, 3200.0, 6500.0])), name=f"light{j + 2}",
        ))  # fmt: skip
    return _studio_spec(f"studio_r{index:04d}", tuple(boxes))


def random_specs(n: int, seed: int = 0) -> list[MapSpec]:
    """``n`` maps whose kind and parameters are drawn at random (one generator from ``seed``;
    map ``i`` is the same for any ``n`` > i): a kind uniformly of sun and sky (elevation 2-80
    degrees, any azimuth, turbidity 2-8), overcast (zenith radiance 0.5-2, 5,500-8,500 K,
    ground albedo 0.05-0.4), studio (:func:`_random_studio`) or interior (a warm or cool room
    of a random variant, jittered by its own stream as in the default set). File stems start
    with the kind, so ``envmaps.envmap_family`` knows them, and carry ``_r<index>``."""
    specs = []
    for i in range(n):
        rng = np.random.default_rng([seed, _RANDOM_STREAM, i])
        kind = _RANDOM_KINDS[int(rng.integers(len(_RANDOM_KINDS)))]
        if kind == "sunsky":
            el, az, t = int(rng.integers(2, 81)), int(rng.integers(0, 360)), int(rng.integers(2, 9))
            spec = _sunsky_spec(el, az, t)
            spec = dataclasses.replace(spec, name=f"sunsky_r{i:04d}_" + spec.name[len("sunsky_") :])
        elif kind == "overcast":
            zenith, kelvin = round(float(rng.uniform(0.5, 2.0)), 2), round(rng.uniform(5500, 8500))
            albedo = round(float(rng.uniform(0.05, 0.4)), 2)
            spec = dataclasses.replace(_overcast_spec(0, zenith, float(kelvin), albedo),
                                       name=f"overcast_r{i:04d}")  # fmt: skip
        elif kind == "studio":
            spec = _random_studio(i, rng)
        else:
            tone, variant = str(rng.choice(["warm", "cool"])), int(rng.integers(1, 4))
            spec = _interior_spec(tone, variant)
            spec = dataclasses.replace(spec, name=f"interior_{tone}_r{i:04d}_v{variant}")
        specs.append(spec)
    return specs


def map_rng(seed: int, name: str) -> np.random.Generator:
    """Each map's own random stream, from the seed and its name (independent of the order)."""
    return np.random.default_rng([seed, zlib.crc32(name.encode())])


# --------------------------------------------------------------------------------------------
# Outputs


def tone_map(envmap: np.ndarray, key: float = 0.18) -> np.ndarray:
    """sRGB-encoded display image in [0, 1] of a radiance map: Reinhard et al. 2002 global
    operator (log-average luminance scaled to ``key``, then L / (1 + L))."""
    y = luminance(envmap)
    log_avg = np.exp(np.mean(np.log(1e-6 + y)))
    scaled = key / log_avg * y
    ratio = np.where(y > 0, scaled / (1.0 + scaled) / np.maximum(y, 1e-12), 0.0)
    return linear_to_srgb(envmap * ratio[..., None])


def write_contact_sheet(path: Path, maps: list[tuple[str, np.ndarray]], columns: int = 4) -> None:
    """Tone-mapped thumbnails with their names, as an 8-bit PNG (deterministic bytes)."""
    rows = [
        {name: tone_map(envmap) for name, envmap in maps[i : i + columns]}
        for i in range(0, len(maps), columns)
    ]
    image_grid(path, rows, panel_size=(3.2, 1.85), fontsize=8, interpolation="nearest")


def _format_params(params: dict) -> str:
    parts = []
    for key, value in params.items():
        if isinstance(value, list):
            parts.append("; ".join(value))
        elif key == "room":
            parts.append(str(value))
        else:
            parts.append(f"{key}={value:g}" if isinstance(value, float | int) else f"{key}={value}")
    return ", ".join(parts)


def write_readme(path: Path, records: list[MapRecord], config: GenerateConfig) -> None:
    """The folder's README: the table of generated maps and how to add your own."""
    rows = [
        f"| `{r.file}` | {r.kind} | {_format_params(r.params)} | {r.mean_radiance:.4g} | "
        f"{r.max_value:.4g} | {'' if r.sun_elevation is None else f'{r.sun_elevation:g}°'} |"
        for r in records
    ]
    # The output folder is left out so that the README does not depend on where it was written.
    resolved = {k: v for k, v in dataclasses.asdict(config).items() if k != "out"}
    text = _README.format(
        count=len(records),
        width=config.res,
        height=config.res // 2,
        table="\n".join(rows),
        config=json.dumps(resolved, sort_keys=True),
    )
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


_README = """# Environment maps

HDR lat-long (equirectangular) environment maps that light the faces of the dataset. This file,
the maps and `contact_sheet.png` are written by `python -m envmaps.generate --out envmaps`
(`make envmaps`); edit the generator, not this file.

- {count} maps of {width} x {height} texels, float16 OpenEXR (ZIP), linear sRGB (Rec. 709
  primaries) radiance. Units are each source's own: Mitsuba's `sunsky` units for the skies,
  relative units (zenith or key light about 1) for the others. Consumers normalise with
  `envmaps.normalise_exposure` (mean luminance radiance over the sphere = 1), so only the
  shape of the lighting matters.
- Orientation (Mitsuba's `envmap` convention, world +Y up, the face looks towards +Z): the top
  row is straight up, the centre column (u = 0.5) is in front of the face (+Z), u = 0.25 is +X,
  u = 0 and 1 are behind (-Z). Azimuths below are measured from +Z towards +X, elevations from
  the horizon.
- `sunsky`: Mitsuba 3's Hosek-Wilkie sky (`sunsky` emitter, ground albedo 0.2), evaluated over
  the map with 2 x 2 supersampling. The sun's 0.53° disc is far smaller than a texel, so its
  power (its radiance integrated over the disc) is splatted into a disc of radius 1.5 texels
  (at least 0.6°) around the sun direction with weights normalised so that the total power is
  conserved exactly. Below the horizon: a grey Lambertian ground, radiance 0.2 x E_h / pi,
  E_h the horizontal irradiance of sky and sun.
- `overcast`: the CIE standard overcast sky L = Lz (1 + 2 cos theta) / 3 (Moon & Spencer 1942)
  with CIE daylight colour, over a Lambertian ground (albedo x E_h / pi).
- `studio`: rectangular softboxes (angular size, position, blackbody colour temperature, a
  20% centre-to-edge falloff) on a dark room (albedo 0.04) with a floor (albedo 0.25) lit by
  them.
- `interior_warm` / `interior_cool`: procedural box rooms with noisy Lambertian walls, wood
  or plain floors, tungsten lamps (2700-3000 K), fluorescent/LED panels (5000-6500 K) and
  windows showing daylight; direct lighting plus an integrating-sphere estimate of the
  inter-reflections. Seeded (`--seed`).

Mean radiance is the solid-angle-weighted mean luminance over the sphere; max is the largest
channel value (float16 holds up to 65504).

| file | kind | parameters | mean radiance | max | sun elevation |
|---|---|---|---|---|---|
{table}

![contact sheet](contact_sheet.png)

## Adding your own HDRIs

Drop lat-long `.exr` (or Radiance `.hdr`) files into this folder, for example from
[Poly Haven](https://polyhaven.com/hdris) (CC0): `envmaps.list_envmaps` picks up every `.exr` /
`.hdr` file here, and `envmaps.read_envmap` checks each one (3 channels, or 4 with the alpha
dropped; finite; non-negative; width = 2 x height). Standard equirectangular files such as Poly
Haven's work unchanged: their top row is up, which is all that matters, since they are read in
the orientation above (centre column towards +Z) and the dataset rotates every map about +Y at
random anyway. Any absolute brightness is fine: exposure is normalised.
Large files (4k and above) are best downsampled to 512 x 256 or so for UV rendering.

Generated with: `{config}`
"""


def generate(config: GenerateConfig, progress: str | None = None) -> list[MapRecord]:
    """Write every map of :func:`default_specs` (of :func:`random_specs` with ``--random``),
    plus the contact sheet and README. progress: a progress bar of that title instead of a
    line per map ("": neither)."""
    if config.res < 16 or config.res % 4:
        raise ValueError(f"--res must be a multiple of 4 and at least 16, got {config.res}")
    if config.random < 0:
        raise ValueError(f"--random must be 0 or more, got {config.random}")
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    height = config.res // 2
    records, thumbnails = [], []
    specs = random_specs(config.random, config.seed) if config.random else default_specs()
    if progress is not None:
        from tqdm import tqdm

        specs = tqdm(specs, desc=progress, unit="map", dynamic_ncols=True, disable=not progress)
    for spec in specs:
        envmap, extra = spec.build(height, map_rng(config.seed, spec.name))
        write_envmap(out / f"{spec.name}.exr", envmap, half=True)
        stored = envmap.astype(np.float16).astype(np.float32)  # statistics of what was written
        records.append(
            MapRecord(
                file=f"{spec.name}.exr",
                kind=spec.kind,
                params={**spec.params, **extra},
                mean_radiance=mean_radiance(stored),
                max_value=float(stored.max()),
                sun_elevation=spec.sun_elevation,
            )
        )
        thumbnails.append((spec.name, stored))
        if progress is None:
            print(f"{spec.name}.exr  mean {records[-1].mean_radiance:.4g}  max {stored.max():.4g}")
    if config.contact_sheet:  # a random set's sheet shows its first 32 maps
        write_contact_sheet(out / "contact_sheet.png", thumbnails[:32])
    if config.readme:
        write_readme(out / "README.md", records, config)
    return records


def main(argv: list[str] | None = None) -> list[MapRecord]:
    """Command-line entry point (tyro): ``python -m envmaps.generate --out envmaps``."""
    import tyro

    return generate(tyro.cli(GenerateConfig, args=argv))


if __name__ == "__main__":
    main()
