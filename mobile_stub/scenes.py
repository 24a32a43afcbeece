"""Randomised foggy drives that share none of the visibility estimator's assumptions (numpy + OpenCV).

`draw_drive(seed, index)` draws one drive from what real cameras and roads span; `SceneDrive` renders
its frames. Every pixel's ray is cast against a road surface that is bent (a grade change: height
``c Z²/2`` over forward distance ``Z``; a curve: centre line at ``κ Z²/2``), then against the scene's
boxes (posts, trees, buildings, signs, a vehicle ahead, oncoming cars). What differs from the
flat-world model the estimator is built on (`fogsight.runtime.camera`):

* attenuation over each ray's Euclidean path length, not the depth along the optical axis;
* a fog luminance A∞ that differs from the clear sky's (the sky seen through a fog layer of finite
  thickness: A∞ near the horizon, the sky's own luminance higher up);
* the road bent in height and heading, cameras rolled, pitched −2..+6° with a pitch oscillation, a
  principal point up to 3 % off-centre, a calibration that knows only the mounting pitch;
* a road whose intrinsic luminance varies: albedo patches, wet dark asphalt with a grazing sheen,
  transverse cracks, tree shadows across the lanes, worn or missing markings;
* image formation: lens blur, vignetting, exposure with the sky sometimes clipped, shot and read
  noise, an sRGB-like tone curve with a random contrast, JPEG at quality 60–95.

World frame: X to the right, Y up, Z forward, the camera's optical centre at (0, H, 0) above the
road under the car. Radiance is linear and relative (a white Lambertian surface under the overcast
sky is 1). Frames are RGB uint8 (H, W, 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from fogsight.runtime.camera import Camera
from fogsight.runtime.physics import inflection_row

FPS = 25.0
NOISE_PAD = 64  # px of margin on the noise field
TONE_LEVELS = 4096  # 12-bit sensor levels into the tone curve
SKY_T = 1e9  # ray parameter of the sky
MAX_T = 4000.0  # road hits beyond this are sky haze
SIZES = ((512, 383), (640, 480), (960, 540), (1280, 720))
DISTANCE_BINS_M = (30.0, 50.0, 100.0, 150.0, 200.0, 300.0)
CLEAR_SHARE = 0.15
SRGB_GAMMA = 2.2  # the encoding a drive's camera states (its true tone curve is drawn per drive)
VIS_RANGE_M = (20.0, 300.0)  # k from 0.01 to 0.15


def camera_class(width: int, focal_px: float) -> str:
    """Resolution and field of view, the two things that set what a camera resolves."""
    fov = "wide" if focal_px < 0.9 * width else ("tele" if focal_px > 1.3 * width else "normal")
    return f"{width}px-{fov}"


@dataclass(frozen=True)
class Box:
    """An axis-aligned box: lateral centre on the road (m from the road's centre line), forward
    position s along the road (m, its near face), width, length, height (m), bottom above the
    road (m), RGB albedo; ``speed`` m/s along the road (negative: oncoming)."""

    x: float
    s: float
    width: float
    length: float
    height: float
    colour: tuple[float, float, float]
    bottom: float = 0.0
    speed: float = 0.0


@dataclass(frozen=True)
class DriveSpec:
    """Everything drawn for one drive (seeded by (seed, index), independent of other drives)."""

    seed: int
    index: int
    width: int
    height: int
    focal_px: float
    cx: float
    cy: float
    mount_height_m: float
    pitch_deg: float  # mounting pitch (positive looking down); the calibration's value
    roll_deg: float
    pitch_amp_deg: float
    pitch_period_s: float
    k: float  # 1/m; 0 < k < 0.0015 is the haze of a clear day
    clear: bool
    airlight: tuple[float, float, float]  # A∞, linear RGB
    sky: tuple[float, float, float]  # clear sky at the horizon
    sky_zenith: tuple[float, float, float]
    fog_top_m: float
    grade: float  # c, 1/m
    curve: float  # κ, 1/m
    speed_ms: float
    lanes_right: int
    lanes_left: int
    lane_m: float
    lane_offset_m: float  # camera's lateral offset from its lane centre
    centre_line: str  # solid | dashed | double | none
    edge_left: str  # solid | worn | none
    edge_right: str
    lane_dash: str  # dashed | worn | none
    dash_period_m: float
    dash_duty: float
    marking_m: float
    asphalt: tuple[float, float, float]
    patch_amp: float
    grain_amp: float
    wet: bool
    crack_every_m: float
    shadow_share: float
    ground: tuple[float, float, float]
    shoulder_m: float
    exposure: float  # linear gain: A∞ (or the clear sky) maps to this share of white
    tone_gamma: float
    contrast: float
    vignette: float
    blur_px: float
    shot_noise: float
    read_noise: float
    jpeg: int
    vehicle_m: float | None  # initial gap to a vehicle ahead
    oncoming: bool
    objects: tuple[Box, ...] = field(repr=False)

    @property
    def visibility_m(self) -> float:
        """Meteorological visibility 3/k (inf for a clear drive)."""
        return math.inf if self.clear else 3.0 / self.k

    @property
    def camera(self) -> Camera:
        """What the estimator is told: the intrinsics, the mount height, the mounting pitch and that
        the frames are sRGB-encoded (the nominal tone_gamma 2.2 a phone camera states; the drive's own
        curve is γ 2.0–2.6 with an S-curve of random strength)."""
        return Camera(
            width=self.width,
            height=self.height,
            focal_px=self.focal_px,
            cx=self.cx,
            cy=self.cy,
            mount_height_m=self.mount_height_m,
            pitch_deg=self.pitch_deg,
            tone_gamma=SRGB_GAMMA,
        )

    @property
    def camera_class(self) -> str:
        return camera_class(self.width, self.focal_px)

    def separation_px(self) -> float:
        """v_i − v_h that the visibility puts on the flat-world model, k λ / 2 (0 for clear drives)."""
        if self.clear:
            return 0.0
        return float(inflection_row(self.k, 0.0, self.camera.lam()))


def _grey(rng, lo, hi, tint=0.04) -> tuple[float, float, float]:
    base = rng.uniform(lo, hi)
    return tuple(float(base * (1.0 + rng.uniform(-tint, tint))) for _ in range(3))


def draw_drive(seed: int, index: int, frames: int = 30) -> DriveSpec:
    """Drive ``index`` of the suite seeded ``seed``: the same pair gives the same drive, in any order."""
    rng = np.random.default_rng([int(seed), int(index)])
    width, height = SIZES[rng.integers(len(SIZES))]
    focal = rng.uniform(0.6, 1.6) * width
    cx = (width - 1) / 2 + rng.uniform(-0.03, 0.03) * width
    cy = (height - 1) / 2 + rng.uniform(-0.03, 0.03) * height
    clear = bool(rng.random() < CLEAR_SHARE)
    if clear:
        k = float(rng.uniform(0.0, 0.0015))
    else:
        lo, hi = VIS_RANGE_M
        k = 3.0 / float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    sky = _grey(rng, 0.8, 1.3, 0.06)
    fog_level = rng.uniform(0.7, 1.15) * sky[0]
    airlight = _grey(rng, fog_level, fog_level, 0.03)
    speed = float(rng.uniform(8.0, 30.0))
    lanes_right, lanes_left = int(rng.integers(1, 3)), int(rng.integers(0, 3))
    lane_m = float(rng.uniform(2.75, 3.75))
    road_right = lanes_right * lane_m
    road_left = lanes_left * lane_m
    length = speed * frames / FPS + 3000.0
    objects = _draw_objects(rng, length, road_left, road_right, lane_m)
    vehicle = float(rng.uniform(10.0, 80.0)) if rng.random() < 0.35 else None
    oncoming = bool(lanes_left > 0 and rng.random() < 0.5)
    return DriveSpec(
        seed=int(seed),
        index=int(index),
        width=int(width),
        height=int(height),
        focal_px=float(focal),
        cx=float(cx),
        cy=float(cy),
        mount_height_m=float(rng.uniform(1.1, 2.6)),
        pitch_deg=float(rng.uniform(-2.0, 6.0)),
        roll_deg=float(rng.uniform(-1.5, 1.5)),
        pitch_amp_deg=float(rng.uniform(0.05, 0.4)),
        pitch_period_s=float(rng.uniform(0.6, 2.5)),
        k=k,
        clear=clear,
        airlight=airlight,
        sky=sky,
        sky_zenith=tuple(float(c * rng.uniform(0.6, 1.0)) for c in sky),
        fog_top_m=float(rng.uniform(60.0, 400.0)),
        grade=float(rng.uniform(-1e-4, 1e-4)),
        curve=float(rng.uniform(-1.0, 1.0) / 1000.0),
        speed_ms=speed,
        lanes_right=lanes_right,
        lanes_left=lanes_left,
        lane_m=lane_m,
        lane_offset_m=float(rng.uniform(-0.35, 0.35)),
        centre_line=str(rng.choice(["solid", "dashed", "double", "none"])) if lanes_left else "none",
        edge_left=str(rng.choice(["solid", "worn", "none"])),
        edge_right=str(rng.choice(["solid", "solid", "worn", "none"])),
        lane_dash=str(rng.choice(["dashed", "worn", "none"])),
        dash_period_m=float(rng.uniform(9.0, 16.0)),
        dash_duty=float(rng.uniform(0.2, 0.5)),
        marking_m=float(rng.uniform(0.10, 0.22)),
        asphalt=_grey(rng, 0.07, 0.28, 0.03),
        patch_amp=float(rng.uniform(0.02, 0.25)),
        grain_amp=float(rng.uniform(0.05, 0.3)),
        wet=bool(rng.random() < 0.25),
        crack_every_m=float(rng.uniform(4.0, 40.0)) if rng.random() < 0.5 else math.inf,
        shadow_share=float(rng.uniform(0.0, 0.3)) if rng.random() < 0.35 else 0.0,
        ground=(
            float(rng.uniform(0.08, 0.3)),
            float(rng.uniform(0.12, 0.35)),
            float(rng.uniform(0.05, 0.2)),
        ),
        shoulder_m=float(rng.uniform(0.0, 2.5)),
        exposure=float(rng.uniform(0.7, 1.3)),
        tone_gamma=float(rng.uniform(2.0, 2.6)),
        contrast=float(rng.uniform(0.0, 0.5)),
        vignette=float(rng.uniform(0.0, 0.4)),
        blur_px=float(rng.uniform(0.3, 1.3)),
        shot_noise=float(rng.uniform(2e-4, 3e-3)),
        read_noise=float(rng.uniform(1e-3, 6e-3)),
        jpeg=int(rng.integers(60, 96)),
        vehicle_m=vehicle,
        oncoming=oncoming,
        objects=objects,
    )


def _draw_objects(rng, length, road_left, road_right, lane_m) -> tuple[Box, ...]:
    """Posts, trees, buildings and signs along the road at every distance."""
    boxes = []
    post_every = rng.uniform(25.0, 100.0)
    post_dx = rng.uniform(0.5, 2.0)
    for s in np.arange(rng.uniform(0, post_every), length, post_every):
        for x in (road_right + post_dx, -road_left - post_dx):
            boxes.append(Box(float(x), float(s), 0.12, 0.12, 1.0, (0.8, 0.8, 0.78)))
    s = 0.0
    while s < length:
        s += rng.exponential(rng.uniform(8.0, 40.0))
        side = 1 if rng.random() < 0.5 else -1
        edge = road_right if side > 0 else road_left
        kind = rng.random()
        if kind < 0.55:  # a tree: trunk and crown
            x = side * (edge + rng.uniform(2.0, 15.0))
            trunk = rng.uniform(2.0, 4.0)
            brown = _grey(rng, 0.06, 0.15, 0.2)
            crown = (rng.uniform(0.03, 0.1), rng.uniform(0.06, 0.18), rng.uniform(0.02, 0.08))
            boxes.append(Box(float(x), float(s), 0.35, 0.35, float(trunk), brown))
            size = rng.uniform(2.0, 6.0)
            boxes.append(
                Box(float(x), float(s - size / 2), float(size), float(size), float(size * 1.2), crown, trunk)
            )
        elif kind < 0.8:  # a building
            x = side * (edge + rng.uniform(8.0, 40.0))
            colour = _grey(rng, 0.15, 0.6, 0.15)
            boxes.append(
                Box(
                    float(x),
                    float(s),
                    float(rng.uniform(6, 20)),
                    float(rng.uniform(6, 25)),
                    float(rng.uniform(3, 15)),
                    colour,
                )
            )
        else:  # a sign on a pole
            x = side * (edge + rng.uniform(0.8, 3.0))
            boxes.append(Box(float(x), float(s), 0.08, 0.08, 2.0, (0.5, 0.5, 0.5)))
            boxes.append(
                Box(
                    float(x),
                    float(s),
                    float(rng.uniform(0.6, 2.0)),
                    0.05,
                    float(rng.uniform(0.5, 1.5)),
                    _grey(rng, 0.1, 0.8, 0.3),
                    2.0,
                )
            )
    return tuple(boxes)


def _tile(rng, n, sigma) -> np.ndarray:
    """A periodic noise tile of unit standard deviation (float32), blurred by sigma texels."""
    noise = rng.standard_normal((n, n)).astype(np.float32)
    if sigma > 0:  # a periodic Gaussian blur, in the frequency domain
        freq = np.fft.fftfreq(n)
        gauss = np.exp(-2.0 * (math.pi * sigma) ** 2 * (freq[:, None] ** 2 + freq[None, :] ** 2))
        noise = np.fft.ifft2(np.fft.fft2(noise) * gauss).real.astype(np.float32)
    return (noise - noise.mean()) / (noise.std() + 1e-6)


def _sample(tile: np.ndarray, x: np.ndarray, y: np.ndarray, texel_m: float) -> np.ndarray:
    """Bilinear lookup of a periodic tile at world coordinates (m)."""
    n, shape, size = tile.shape[0], x.shape, x.size
    rows = -(-size // 4096)  # remap takes maps under 32767 a side: fold the points into rows
    maps = []
    for coord in (x, y):
        flat = np.zeros(rows * 4096, np.float32)
        flat[:size] = np.mod(coord.reshape(-1) / texel_m, n)
        maps.append(flat.reshape(rows, 4096))
    out = cv2.remap(tile, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    channels = tile.shape[2:] if tile.ndim == 3 else ()
    return out.reshape(-1, *channels)[:size].reshape(*shape, *channels)


def _square_average(s: np.ndarray, width: np.ndarray, period: float, on: float) -> np.ndarray:
    """Mean over [s − w/2, s + w/2] of a square wave that is 1 for the first `on` m of each period."""

    def integral(x):
        return np.floor(x / period) * on + np.minimum(np.mod(x, period), on)

    w = np.maximum(width, 1e-3)
    return (integral(s + w / 2) - integral(s - w / 2)) / w


def _stripe(x: np.ndarray, centre: float, half: float, footprint: np.ndarray) -> np.ndarray:
    """Coverage of a stripe |x − centre| < half by a pixel of lateral footprint (box filter)."""
    return np.clip((half - np.abs(x - centre)) / footprint + 0.5, 0.0, 1.0)


def _tone_curve(gamma: float, contrast: float) -> np.ndarray:
    """Linear sensor level (TONE_LEVELS steps over [0, 1]) → 8-bit: an sRGB-like curve with the
    drive's gamma and a gentle S-curve of strength ``contrast``."""
    x = np.linspace(0.0, 1.0, TONE_LEVELS)
    y = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / gamma) - 0.055)
    y = np.clip(y, 0.0, 1.0)
    y = y + contrast * (y - 0.5) * y * (1 - y) * 2.0
    return np.clip(y * 255.0 + 0.5, 0, 255).astype(np.uint8)


class SceneDrive:
    """The frames of one drawn drive. ``render(i)`` → (RGB uint8 frame, truth dict)."""

    def __init__(self, spec: DriveSpec, frames: int = 30):
        self.spec = spec
        self.frames = int(frames)
        rng = np.random.default_rng([spec.seed, spec.index, 1])
        self._grain = _tile(rng, 256, 0.7)
        # Albedo patches, tree shadows and paint wear share one lookup: three channels, 0.5 m texels.
        self._coarse = np.dstack([_tile(rng, 256, sigma) for sigma in (3.0, 6.0, 0.8)])
        self._noise_rng = np.random.default_rng([spec.seed, spec.index, 2])
        h, w = spec.height, spec.width
        v, u = np.mgrid[0:h, 0:w].astype(np.float32)
        self._xn = (u - spec.cx) / spec.focal_px
        self._yn = (v - spec.cy) / spec.focal_px
        r2 = (self._xn**2 + self._yn**2) * (spec.focal_px / (0.5 * math.hypot(w, h))) ** 2
        self._vignette = (1.0 - spec.vignette * np.clip(r2, 0, 1.5)).astype(np.float32)[..., None]
        self._oncoming = self._draw_oncoming(rng) if spec.oncoming else ()
        self._tone = _tone_curve(spec.tone_gamma, spec.contrast)
        self._object_s = np.array([b.s for b in spec.objects])
        self._object_length = np.array([b.length for b in spec.objects])
        self._object_size = np.array([max(b.width, b.height) for b in spec.objects])
        # One field of unit sensor noise, cropped at a random offset per frame.
        self._noise = self._noise_rng.standard_normal((h + NOISE_PAD, w + NOISE_PAD, 3), dtype=np.float32)

    def _draw_oncoming(self, rng) -> tuple[Box, ...]:
        spec = self.spec
        cars, s = [], 20.0
        while s < 3000.0:
            s += rng.uniform(40.0, 300.0)
            x = -(rng.integers(spec.lanes_left) + 0.5) * spec.lane_m
            colour = _grey(rng, 0.05, 0.7, 0.3)
            cars.append(Box(float(x), float(s), 1.8, 4.5, 1.5, colour, 0.0, -float(rng.uniform(10, 25))))
        return tuple(cars)

    # -- per frame ----------------------------------------------------------------------------

    def pitch_deg_at(self, i: int) -> float:
        spec = self.spec
        return spec.pitch_deg + spec.pitch_amp_deg * math.sin(2 * math.pi * i / FPS / spec.pitch_period_s)

    def horizon_at(self, i: int) -> float:
        """The true row of the horizon of the road plane under the car at the principal point column."""
        spec = self.spec
        theta, roll = math.radians(self.pitch_deg_at(i)), math.radians(spec.roll_deg)
        return spec.cy - spec.focal_px * math.tan(theta) / math.cos(roll)

    def truth(self, i: int) -> dict:
        spec = self.spec
        return {
            "frame": i,
            "k": spec.k,
            "visibility_m": None if spec.clear else spec.visibility_m,
            "clear": spec.clear,
            "horizon_row": self.horizon_at(i),
            "pitch_deg": self.pitch_deg_at(i),
        }

    def _rays(self, i: int):
        """Unit ray directions (world frame) per pixel."""
        spec = self.spec
        theta, roll = math.radians(self.pitch_deg_at(i)), math.radians(spec.roll_deg)
        x, y = self._xn, -self._yn  # camera frame: x right, y up, z forward (= 1)
        cr, sr = math.cos(roll), math.sin(roll)
        x, y = x * cr - y * sr, x * sr + y * cr
        ct, st = math.cos(theta), math.sin(theta)
        dy = y * ct - st
        dz = y * st + ct
        norm = np.sqrt(x * x + dy * dy + dz * dz)
        return x / norm, dy / norm, dz / norm

    def render(self, i: int) -> tuple[np.ndarray, dict]:
        if not 0 <= i < self.frames:
            raise IndexError(f"frame {i} outside 0..{self.frames - 1}")
        spec = self.spec
        dx, dy, dz = self._rays(i)
        position = spec.speed_ms * i / FPS
        t = self._road_hits(dx, dy, dz)
        colour = self._road_colour(t, dx, dy, dz, position)
        self._boxes(t, colour, dx, dy, dz, position, i)
        radiance = self._fog(t, colour, dy)
        return self._image(radiance), self.truth(i)

    def _road_hits(self, dx, dy, dz) -> np.ndarray:
        """Ray parameter (Euclidean distance, m) of the first hit on the bent road surface; SKY_T if none."""
        spec = self.spec
        a = 0.5 * spec.grade * dz * dz
        b = -dy
        c0 = -spec.mount_height_m
        disc = b * b - 4.0 * a * c0
        ok = disc >= 0
        root = np.sqrt(np.where(ok, disc, 0.0))
        q = -0.5 * (b + np.where(b >= 0, root, -root))
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = np.where(np.abs(a) > 1e-12, q / a, np.inf)
            t2 = np.where(q != 0, c0 / q, np.inf)
        t1 = np.where(t1 > 0, t1, np.inf)
        t2 = np.where(t2 > 0, t2, np.inf)
        t = np.minimum(t1, t2)
        t = np.where(ok & (t < MAX_T), t, SKY_T)
        return t.astype(np.float32)

    def _road_colour(self, t, dx, dy, dz, position) -> np.ndarray:
        """The ground's colour (linear RGB) where a ray hits it and the fog leaves anything of it."""
        selected = (t < SKY_T) & (self.spec.k * t < 8.0)  # e^-8 of the ground is below a grey level
        colour = np.zeros((*t.shape, 3), np.float32)
        rows = np.flatnonzero(selected.any(axis=1))
        if rows.size:  # the slab of rows that holds ground (views, no gathering)
            slab = slice(rows[0], rows[-1] + 1)
            tr = np.where(selected[slab], t[slab], 1.0)
            colour[slab] = self._ground(tr, dx[slab], dy[slab], dz[slab], position)
            colour[slab] *= selected[slab, :, None]
        return colour

    def _ground(self, tr, dx, dy, dz, position) -> np.ndarray:
        """Ground colour (…, 3) of rays that hit it at ray parameter tr."""
        spec = self.spec
        z = tr * dz
        x = tr * dx - 0.5 * spec.curve * z * z  # lateral from the camera's lane line, along the road
        x_road = x + 0.5 * spec.lane_m + spec.lane_offset_m  # from the road's centre line, right positive
        s = z + position
        foot_x = np.maximum(tr / spec.focal_px, 1e-4)
        graze = np.maximum(-dy + spec.grade * z * dz, 2e-3)
        foot_s = foot_x / graze
        right_edge = spec.lanes_right * spec.lane_m
        left_edge = -spec.lanes_left * spec.lane_m
        on_road = (x_road > left_edge) & (x_road < right_edge)

        grain = _sample(self._grain, x_road, s, 0.04) * np.clip(0.04 / np.maximum(foot_x, foot_s), 0, 1)
        coarse = _sample(self._coarse, x_road, s, 0.5)
        patch = coarse[..., 0] * np.clip(0.5 / foot_s, 0, 1)
        albedo = np.float32(1.0) + spec.grain_amp * grain + spec.patch_amp * patch
        asphalt = np.asarray(spec.asphalt, np.float32) * (0.55 if spec.wet else 1.0)
        ground = np.asarray(spec.ground, np.float32)
        shoulder = np.asarray((0.35, 0.33, 0.3), np.float32)
        dist_out = np.where(x_road > right_edge, x_road - right_edge, left_edge - x_road)
        base = np.where(
            on_road[..., None], asphalt, np.where((dist_out < spec.shoulder_m)[..., None], shoulder, ground)
        )
        colour = base * albedo[..., None]

        if math.isfinite(spec.crack_every_m):  # transverse cracks, dark, 3 cm wide
            crack = _square_average(s, foot_s, spec.crack_every_m, 0.03)
            colour *= (1.0 - 0.6 * crack * on_road)[..., None]
        paint = np.zeros_like(tr)
        half = spec.marking_m / 2
        wear = np.clip(0.6 + 0.5 * coarse[..., 2], 0, 1)
        lines = []
        if spec.edge_right != "none":
            lines.append((right_edge - half - 0.1, spec.edge_right, None))
        if spec.edge_left != "none" and spec.lanes_left:
            lines.append((left_edge + half + 0.1, spec.edge_left, None))
        if spec.centre_line in ("solid", "double"):
            for c in (0.0,) if spec.centre_line == "solid" else (-0.15, 0.15):
                lines.append((c, "solid", None))
        if spec.centre_line == "dashed":
            lines.append((0.0, "solid", "dash"))
        if spec.lane_dash != "none":
            for lane in range(1, spec.lanes_right):
                lines.append((lane * spec.lane_m, spec.lane_dash, "dash"))
            for lane in range(1, spec.lanes_left):
                lines.append((-lane * spec.lane_m, spec.lane_dash, "dash"))
        for centre, style, dash in lines:
            cover = _stripe(x_road, centre, half, foot_x)
            if dash:
                cover = cover * _square_average(
                    s, foot_s, spec.dash_period_m, spec.dash_duty * spec.dash_period_m
                )
            if style == "worn":
                cover = cover * wear
            paint = np.maximum(paint, cover)
        paint_colour = np.asarray((0.75, 0.75, 0.72), np.float32)
        colour = colour * (1 - paint[..., None]) + paint_colour * paint[..., None]

        if spec.wet:  # a sheen at grazing angles: the road reflects the sky ahead
            sheen = 0.35 * np.exp(-graze / 0.03) * on_road
            colour += sheen[..., None] * np.asarray(spec.sky, np.float32) * 0.3
        if spec.shadow_share > 0:  # tree shadows across the lanes, fixed on the ground
            sh = coarse[..., 1]
            shade = np.clip((sh - (1.2 - 3 * spec.shadow_share)) * 4.0, 0, 1) * np.clip(1.0 / foot_s, 0, 1)
            colour *= (1.0 - 0.55 * shade)[..., None]
        return colour.astype(np.float32)

    def _boxes(self, t, colour, dx, dy, dz, position, i) -> None:
        """Cast the rays against the scene's boxes (nearest hit wins); updates t and colour in place."""
        spec = self.spec
        # Only the boxes in front that the fog leaves visible and that cover a good part of a pixel.
        z0 = self._object_s - position
        far = min(2500.0, 8.0 / spec.k) if spec.k > 0 else 2500.0
        size = self._object_size * spec.focal_px / np.maximum(z0, 1.0)
        keep = np.flatnonzero((z0 + self._object_length > 1.0) & (z0 < far) & (size > 0.3))
        boxes = [spec.objects[j] for j in keep]
        if spec.vehicle_m is not None:
            gap = spec.vehicle_m * (1.0 + 0.1 * math.sin(i / FPS))
            x = 0.5 * spec.lane_m
            boxes.append(Box(x, position + gap, 1.8, 4.5, 1.5, (0.12, 0.12, 0.14), 0.0, 0.0))
        t_s = i / FPS
        for car in self._oncoming:
            boxes.append(Box(car.x, car.s + car.speed * t_s, car.width, car.length, car.height, car.colour))
        cam_x = 0.5 * spec.lane_m + spec.lane_offset_m  # camera from the road's centre line
        h, w = t.shape
        f, cx, cy = spec.focal_px, spec.cx, spec.cy
        theta, roll = math.radians(self.pitch_deg_at(i)), math.radians(spec.roll_deg)
        ct, st, cr, sr = math.cos(theta), math.sin(theta), math.cos(roll), math.sin(roll)
        # Overcast shading per face: entered from -x, from +x, top or bottom, near face, far face.
        sun = np.asarray((0.75, 0.6, 1.0, 0.85, 0.7), np.float32)
        for b in boxes:
            z0 = b.s - position
            if z0 + b.length < 1.0 or z0 > 2500.0:
                continue
            zc = max(z0, 1.0)
            xc = 0.5 * spec.curve * zc * zc + (b.x - cam_x)
            yc = 0.5 * spec.grade * zc * zc + b.bottom
            lo = np.array((xc - b.width / 2, yc - spec.mount_height_m, max(z0, 0.5)))
            hi = np.array((xc + b.width / 2, yc + b.height - spec.mount_height_m, z0 + b.length))
            # screen bounding box of the corners (camera at the origin here)
            corners = np.array(
                [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
            )
            yy = corners[:, 1] * ct + corners[:, 2] * st  # world → camera: undo pitch
            zz = -corners[:, 1] * st + corners[:, 2] * ct
            if np.all(zz < 0.3):
                continue
            zz = np.maximum(zz, 0.3)
            xs, ys = corners[:, 0] / zz, yy / zz
            xs, ys = xs * cr + ys * sr, -xs * sr + ys * cr
            us, vs = cx + f * xs, cy - f * ys
            c0, c1 = max(int(us.min()) - 1, 0), min(math.ceil(us.max()) + 2, w)
            r0, r1 = max(int(vs.min()) - 1, 0), min(math.ceil(vs.max()) + 2, h)
            if c0 >= c1 or r0 >= r1:
                continue
            win = (slice(r0, r1), slice(c0, c1))
            ddx, ddy, ddz = dx[win], dy[win], dz[win]
            with np.errstate(divide="ignore", invalid="ignore"):
                tx0, tx1 = lo[0] / ddx, hi[0] / ddx
                ty0, ty1 = lo[1] / ddy, hi[1] / ddy
                tz0, tz1 = lo[2] / ddz, hi[2] / ddz
            tmin = np.stack((np.minimum(tx0, tx1), np.minimum(ty0, ty1), np.minimum(tz0, tz1)))
            tmax = np.minimum(np.minimum(np.maximum(tx0, tx1), np.maximum(ty0, ty1)), np.maximum(tz0, tz1))
            tmin = np.nan_to_num(tmin, nan=-np.inf)
            face = np.argmax(tmin, axis=0)
            enter = np.max(tmin, axis=0)
            hit = (enter < tmax) & (enter > 0) & (enter < t[win])
            if not hit.any():
                continue
            side = np.where(
                face == 0, np.where(ddx > 0, 0, 1), np.where(face == 1, 2, np.where(ddz > 0, 3, 4))
            )
            tone = sun[side][..., None] * np.asarray(b.colour, np.float32)
            t[win] = np.where(hit, enter, t[win])
            colour[win] = np.where(hit[..., None], tone, colour[win])

    def _fog(self, t, colour, dy) -> np.ndarray:
        """Koschmieder over the Euclidean path; the sky through a fog layer of finite thickness."""
        spec = self.spec
        # A clear day's faint haze has the sky's colour at the horizon.
        air = np.asarray(spec.sky if spec.clear else spec.airlight, np.float32)
        sky = t >= SKY_T
        trans = np.exp(-spec.k * np.where(sky, 0.0, t))[..., None]
        out = air + (colour - air) * trans
        elev = np.clip(dy[sky], 0.0, 1.0)[:, None]
        horizon, zenith = np.asarray(spec.sky, np.float32), np.asarray(spec.sky_zenith, np.float32)
        clear_sky = horizon + (zenith - horizon) * np.sqrt(elev)
        sky_trans = np.exp(-spec.k * spec.fog_top_m / np.maximum(elev, 1e-3))
        out[sky] = air + (clear_sky - air) * sky_trans
        return out

    def _image(self, radiance: np.ndarray) -> np.ndarray:
        """Lens blur, vignetting, exposure, sensor noise, tone curve, 8 bits, JPEG."""
        spec = self.spec
        x = cv2.GaussianBlur(radiance, (0, 0), spec.blur_px)
        reference = spec.sky[0] if spec.clear else spec.airlight[0]
        x = x * self._vignette * np.float32(spec.exposure / reference)
        dv, du = self._noise_rng.integers(0, NOISE_PAD, 2)
        noise = self._noise[dv : dv + spec.height, du : du + spec.width]
        x = x + noise * np.sqrt(spec.shot_noise * np.maximum(x, 0) + spec.read_noise**2)
        levels = np.clip(x * (TONE_LEVELS - 1) + 0.5, 0, TONE_LEVELS - 1).astype(np.uint16)
        rgb = self._tone[levels]
        _ok, data = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, spec.jpeg])
        return np.ascontiguousarray(cv2.imdecode(data, cv2.IMREAD_COLOR)[..., ::-1])
