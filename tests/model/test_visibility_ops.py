"""The per-frame visibility ops: each step on a case with a known answer, then whole synthetic drives."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fogsight.mobile_stub.synth import SynthDrive  # noqa: E402
from fogsight.model import visibility as V  # noqa: E402
from fogsight.model.visibility_module import CAMERA_INPUTS, Visibility  # noqa: E402
from fogsight.runtime import physics  # noqa: E402
from fogsight.runtime.camera import DEFAULT_CAMERA  # noqa: E402

from ..oracles.region_growing import grow_region  # noqa: E402
from .markings import painted_across  # noqa: E402


def t(value) -> torch.Tensor:
    return torch.tensor(value, dtype=torch.float32)


def camera_tensors(camera=DEFAULT_CAMERA) -> list[torch.Tensor]:
    return [t(float(getattr(camera, name))) for name in CAMERA_INPUTS]


def test_grey_is_the_bt601_luma_of_physics_and_of_kornia():
    kornia = pytest.importorskip("kornia")
    frame = np.random.default_rng(0).integers(0, 256, (7, 9, 3), dtype=np.uint8)
    opencv = cv2.cvtColor(frame.astype(np.float32), cv2.COLOR_RGB2GRAY)  # OpenCV's BT.601 luma
    got = V.frame_grey(torch.from_numpy(frame)).numpy()
    # float32 levels up to 255: a few ulps of 255.
    np.testing.assert_allclose(got, physics.luma(frame), atol=3e-5, rtol=0)
    planes = torch.from_numpy(frame).permute(2, 0, 1).unsqueeze(0).to(torch.float32)
    theirs = kornia.color.rgb_to_grayscale(planes, rgb_weights=torch.tensor(physics.BT601))[0, 0]
    np.testing.assert_allclose(got, theirs.numpy(), atol=3e-5, rtol=0)
    np.testing.assert_allclose(got, opencv, atol=1e-3, rtol=0)


@pytest.mark.parametrize("alpha", [1.0, 2.0, 3.0])
def test_deriche_kernels_are_normalised(alpha):
    smooth, deriv = V.deriche_kernels(alpha)
    r = V.deriche_radius(alpha)
    x = torch.arange(-r, r + 1, dtype=torch.float32)
    assert smooth.numel() == deriv.numel() == 2 * r + 1
    assert abs(float(smooth.sum()) - 1) < 1e-6 and abs(float((x * deriv).sum()) - 1) < 1e-6
    assert torch.allclose(smooth, smooth.flip(0)) and torch.allclose(deriv, -deriv.flip(0))
    # A ramp of slope 1 has a derivative of 1 away from the borders.
    ramp = torch.arange(40, dtype=torch.float32).reshape(1, -1).expand(30, -1) * 1.0
    gx, gy = V.deriche_gradient(ramp, alpha)
    assert torch.allclose(gx[:, r:-r], torch.ones_like(gx[:, r:-r]), atol=1e-4)
    assert gy.abs().max() < 1e-4


@pytest.mark.parametrize("shape", [(24, 24), (383, 512), (37, 600), (101, 157), (600, 37)])
def test_banded_deriche_gradient_is_the_direct_separable_convolution(shape):
    grey = torch.from_numpy(np.random.default_rng(shape[0]).uniform(0, 255, shape).astype(np.float32))
    smooth, deriv = V.deriche_kernels(2.0)
    r = (smooth.numel() - 1) // 2
    x = torch.nn.functional.pad(grey.reshape(1, 1, *shape), (r, r, r, r), mode="replicate")
    conv = torch.nn.functional.conv2d
    gx = conv(conv(x, deriv.reshape(1, 1, 1, -1)), smooth.reshape(1, 1, -1, 1))[0, 0]
    gy = conv(conv(x, smooth.reshape(1, 1, 1, -1)), deriv.reshape(1, 1, -1, 1))[0, 0]
    got_x, got_y = V.deriche_gradient(grey, 2.0)
    assert got_x.shape == got_y.shape == shape
    assert torch.allclose(got_x, gx, atol=1e-3) and torch.allclose(got_y, gy, atol=1e-3)


def test_grey_is_exact_on_the_levels():
    frame = torch.from_numpy(np.random.default_rng(1).integers(0, 256, (31, 17, 3), dtype=np.uint8))
    planes = frame.permute(2, 0, 1).to(torch.float64)
    permille = sum(w * planes[c] for c, w in enumerate(physics.BT601_PERMILLE))
    expected = permille.to(torch.float32) * torch.tensor(1.0 / 1000.0, dtype=torch.float32)
    assert torch.equal(V.frame_grey(frame), expected)


def test_edges_of_a_step_image_are_one_thin_column():
    grey = torch.zeros(40, 60)
    grey[:, 30:] = 100.0
    edges = V.canny_deriche(grey, 2.0, t(2.0), t(5.0), 8)
    columns = torch.nonzero(edges.edges.sum(dim=0)).reshape(-1).tolist()
    assert columns in ([29], [30])
    assert bool((edges.edges[:, columns[0]] == 1).all())
    assert float(edges.gx[:, columns[0]].min()) > 0  # brighter to the right
    # A weak step, under the high threshold everywhere, leaves no edge.
    weak = torch.zeros(40, 60)
    weak[:, 30:] = 10.0
    assert float(V.canny_deriche(weak, 2.0, t(2.0), t(5.0), 8).edges.sum()) == 0


def _nms_reference(gx, gy, m):
    """Canny's thinning written out with numpy: sector by sector, both neighbours compared directly."""
    gxx, gyy = gx * gx, gy * gy
    # The four 45° sectors of the gradient direction: |gy/gx| below tan 22.5° or above tan 67.5°.
    horizontal = gyy <= np.float32(math.tan(math.radians(22.5)) ** 2) * gxx
    vertical = gyy >= np.float32(math.tan(math.radians(67.5)) ** 2) * gxx
    diagonal = ~(horizontal | vertical)
    same = gx * gy > 0
    padded = np.pad(m, 1)
    height, width = m.shape

    def at(dv, du):
        return padded[1 + dv : 1 + dv + height, 1 + du : 1 + du + width]

    keep = np.zeros(m.shape, bool)
    for sector, (dv, du) in (
        (horizontal, (0, 1)),
        (vertical, (1, 0)),
        (diagonal & same, (1, 1)),
        (diagonal & ~same, (1, -1)),
    ):
        keep |= sector & (m > at(-dv, -du)) & (m >= at(dv, du))
    return keep, vertical


def test_thinning_matches_the_two_neighbour_reference():
    rng = np.random.default_rng(4)
    gx = rng.normal(0, 5, (33, 47)).astype(np.float32)
    gy = rng.normal(0, 5, (33, 47)).astype(np.float32)
    gx[10:14, 5:20] = 2.0  # plateaus: exactly one pixel of a run survives per direction
    gy[10:14, 5:20] = 0.0
    m = gx * gx + gy * gy
    keep, vertical = V.non_maximum_suppression(*(torch.from_numpy(a) for a in (gx, gy, m)))
    expected_keep, expected_vertical = _nms_reference(gx, gy, m)
    np.testing.assert_array_equal(keep.numpy(), expected_keep)
    np.testing.assert_array_equal(vertical.numpy(), expected_vertical)


@pytest.mark.parametrize("length", [1, 2, 15, 16, 17, 100, 383, 480])
def test_running_max_is_the_cumulative_maximum(length):
    x = np.random.default_rng(length).normal(0, 50, (2, length)).astype(np.float32)
    got = V.running_max_down(torch.from_numpy(x)).numpy()
    np.testing.assert_array_equal(got, np.maximum.accumulate(x, axis=1))
    assert V.running_max_down(torch.from_numpy(x[0])).shape == (length,)


def test_monotone_profile_is_non_increasing_and_flat_above_the_top():
    rng = np.random.default_rng(5)
    profile = torch.from_numpy((200 - np.arange(120) + rng.normal(0, 6, 120)).astype(np.float32))
    mono = V.monotone_profile(profile, torch.tensor(30), 1.5).numpy()
    assert (np.diff(mono) <= 1e-4).all()
    assert np.ptp(mono[:25]) < 1e-3  # the rows above the top repeat the top row


def test_hysteresis_keeps_weak_pixels_connected_to_strong_ones():
    scipy_ndimage = pytest.importorskip("scipy.ndimage")
    rng = np.random.default_rng(3)
    weak = rng.random((50, 70)) < 0.45
    strong = weak & (rng.random((50, 70)) < 0.05)
    got = V.hysteresis(torch.from_numpy(strong).float(), torch.from_numpy(weak).float(), 3500).numpy()
    labels, _ = scipy_ndimage.label(weak, structure=np.ones((3, 3)))
    expected = np.isin(labels, np.unique(labels[strong])) & weak
    np.testing.assert_array_equal(got > 0.5, expected)
    # Bounded: a chain longer than the number of rounds is cut.
    chain = torch.zeros(1, 20)
    chain[0, :] = 1.0
    seed = torch.zeros(1, 20)
    seed[0, 0] = 1.0
    assert V.hysteresis(seed, chain, 5).nonzero()[:, 1].tolist() == [0, 1, 2, 3, 4, 5]


def _line_edges(lines_uv, height=240, width=320) -> V.Edges:
    """Edges of straight lines given by two end points, with the gradient along each line's normal."""
    edges = torch.zeros(height, width)
    gx, gy = torch.zeros(height, width), torch.zeros(height, width)
    for (u0, v0), (u1, v1) in lines_uv:
        n = int(max(abs(u1 - u0), abs(v1 - v0))) + 1
        s = np.linspace(0, 1, n)
        u, v = np.round(u0 + s * (u1 - u0)).astype(int), np.round(v0 + s * (v1 - v0)).astype(int)
        normal = np.array([-(v1 - v0), u1 - u0], float)
        normal /= np.linalg.norm(normal)
        edges[v, u] = 1.0
        gx[v, u], gy[v, u] = float(normal[0]) * 50, float(normal[1]) * 50
    return V.Edges(edges, gx, gy, gx * gx + gy * gy)


def _line_through(u, v, theta, height, width):
    x, y = u - (width - 1) / 2, v - (height - 1) / 2
    return x * math.cos(theta) + y * math.sin(theta)


def test_hough_finds_known_lines_and_refinement_sharpens_them():
    height, width = 240, 320
    vp = (170.0, 90.0)
    ends = [(20.0, 239.0), (300.0, 239.0), (0.0, 200.0)]
    edges = _line_edges([(vp, end) for end in ends], height, width)
    pixels = V.edge_pixels(edges, height // 2)
    diagonal = t(math.hypot(height, width))
    votes = V.hough_accumulator(pixels, 360, 512, 5, diagonal)
    lines = V.hough_lines(votes, height, width, 4, 9, t(30.0), 15.0)
    assert lines.valid.tolist() == [1.0, 1.0, 1.0, 0.0]
    refined = V.refine_lines(lines, pixels, t(3.0), 5.5 * math.pi / 360)
    for end in ends:
        theta = math.atan2(end[0] - vp[0], -(end[1] - vp[1])) % math.pi  # normal of the line
        rho = _line_through(vp[0], vp[1], theta, height, width)
        coarse = [
            abs(float(a) - theta) + abs(float(r) - rho) / 100
            for a, r in zip(lines.theta, lines.rho, strict=True)
        ]
        i = int(np.argmin(coarse))
        assert abs(float(lines.theta[i]) - theta) < math.radians(1.0) and abs(float(lines.rho[i]) - rho) < 3
        assert abs(float(refined.theta[i]) - theta) < math.radians(0.5)
        assert abs(float(refined.rho[i]) - rho) < 1.0
    point = V.vanishing_point(refined, height, width, t(4.0), t(0.0), t(height - 1.0))
    assert float(point.score) == 3.0
    assert abs(float(point.u) - vp[0]) < 1.5 and abs(float(point.v) - vp[1]) < 1.5


def _max_pool_peaks(votes, lines, nms, min_votes, min_angle_deg):
    """The peak picking the pooled candidates stand in for: max-pool suppression over the whole grid."""
    theta_bins, rho_bins = votes.shape
    theta = torch.arange(theta_bins, dtype=torch.float32) * (math.pi / theta_bins)
    votes = votes * ((theta - math.pi / 2).abs() >= math.radians(min_angle_deg)).float().reshape(-1, 1)
    grid = votes.reshape(1, 1, theta_bins, rho_bins)
    local = torch.nn.functional.max_pool2d(grid, nms, stride=1, padding=nms // 2)
    best, index = torch.topk((grid * (grid >= local)).reshape(-1), lines)
    keep = best >= min_votes
    return sorted(zip(best[keep].tolist(), index[keep].tolist(), strict=True), key=lambda p: (-p[0], p[1]))


@pytest.mark.parametrize(("seed", "rho_bins"), [(0, 512), (1, 512), (2, 512), (3, 512), (4, 509)])
def test_hough_peaks_from_the_pool_are_the_max_pool_peaks(seed, rho_bins):
    rng = np.random.default_rng(seed)
    votes = torch.from_numpy(rng.poisson(2.0, (360, 512)).astype(np.float32))
    for _ in range(12):  # blobs of votes round a few lines, some of them close together
        t0, r0 = int(rng.integers(0, 360)), int(rng.integers(20, 490))
        blob = rng.uniform(20, 120) * np.exp(-0.5 * ((np.arange(-6, 7) / 2.5) ** 2))
        patch = np.outer(blob, np.exp(-0.5 * ((np.arange(-6, 7) / 1.5) ** 2)))
        rows = np.arange(t0 - 6, t0 + 7).clip(0, 359)
        votes[rows.reshape(-1, 1), np.arange(r0 - 6, r0 + 7)] += torch.from_numpy(
            np.round(patch).astype(np.float32)
        )
    votes = votes[:, :rho_bins].contiguous()  # 509: the ρ bins do not fill the last block
    lines = V.hough_lines(votes, 480, 640, 8, 9, t(30.0), 15.0)
    got = sorted(
        (
            float(b),
            round(float(th) * 360 / math.pi) * rho_bins + round((float(r) / 800.0 + 0.5) * rho_bins - 0.5),
        )
        for b, th, r, ok in zip(lines.votes, lines.theta, lines.rho, lines.valid, strict=True)
        if ok > 0
    )
    expected = _max_pool_peaks(votes, 8, 9, 30.0, 15.0)
    assert len(expected) >= 4 and sorted(got) == sorted(expected)


def _lines(pairs, valid=None) -> V.Lines:
    theta = torch.tensor([p[0] for p in pairs], dtype=torch.float32)
    rho = torch.tensor([p[1] for p in pairs], dtype=torch.float32)
    ok = torch.ones(len(pairs)) if valid is None else torch.tensor(valid, dtype=torch.float32)
    return V.Lines(theta, rho, ok * 100, ok)


def test_vanishing_point_of_known_lines():
    height, width = 200, 300
    u, v = 120.0, 70.0
    angles = [0.4, 1.0, 2.3, 2.8]
    lines = [(a, _line_through(u, v, a, height, width)) for a in angles]
    outlier = (1.2, _line_through(250.0, 150.0, 1.2, height, width))
    point = V.vanishing_point(_lines([*lines, outlier]), height, width, t(2.0), t(0.0), t(199.0))
    assert float(point.score) == 4.0
    assert abs(float(point.u) - u) < 1e-2 and abs(float(point.v) - v) < 1e-2
    # Two lines leaning opposite ways give their intersection; an intersection outside the allowed
    # rows is no candidate.
    opposite = [lines[0], lines[2]]
    two = V.vanishing_point(_lines(opposite), height, width, t(2.0), t(0.0), t(199.0))
    assert float(two.score) == 2.0 and abs(float(two.v) - v) < 1e-2
    none = V.vanishing_point(_lines(opposite), height, width, t(2.0), t(100.0), t(199.0))
    assert float(none.score) == 0.0 and math.isfinite(float(none.u)) and math.isfinite(float(none.v))
    invalid = V.vanishing_point(_lines(lines, [0, 0, 0, 0]), height, width, t(2.0), t(0.0), t(199.0))
    assert float(invalid.score) == 0.0 and math.isfinite(float(invalid.v))


def test_only_lines_leaning_opposite_ways_propose_a_vanishing_point():
    """Two lines leaning the same way (a marking's two edges, a kerb beside it) meet at a shallow
    angle, and a near-vertical line (a pole) leans neither way: neither pair proposes a vanishing
    point, though such lines still join the consensus set of one that a pair of the road's two sides
    proposes (and their intersections then count in its centroid)."""
    height, width = 200, 300
    u, v = 120.0, 70.0

    def through(angle, du=0.0, dv=0.0):
        return angle, _line_through(u + du, v + dv, angle, height, width)

    same_side = [through(0.6), through(0.9, dv=8.0)]  # θ < π/2 both: they meet 8 rows off
    point = V.vanishing_point(_lines(same_side), height, width, t(2.0), t(0.0), t(199.0))
    assert float(point.score) == 0.0
    pole = [through(0.05), through(2.4)]  # within 10° of the vertical and a right-hand line
    assert float(V.vanishing_point(_lines(pole), height, width, t(2.0), t(0.0), t(199.0)).score) == 0.0
    # The same-side pair that meets 8 rows off proposes nothing; a pair of opposite lines does, and the
    # same-side line through that point joins its set.
    lines = [*same_side, through(2.4), through(0.05)]
    point = V.vanishing_point(_lines(lines), height, width, t(2.0), t(0.0), t(199.0))
    assert float(point.score) == 3.0
    assert abs(float(point.u) - u) < 1e-2 and abs(float(point.v) - v) < 1e-2


def test_a_perpendicular_pair_of_unused_lines_leaves_the_vanishing_point_finite():
    """Two lines at right angles whose pair is not used (one is invalid) have det = sin(θj − θi) = −1,
    exactly so in float32 for these refined angles (suite drive 17, frame 16): the pair's guarded
    divisor must not become 0, or its 0/0 turns the consensus set's centroid, and so the horizon,
    into NaN."""
    theta = [0.7232, 0.6785, 2.5751, 2.6388, 2.7149, 2.4560, 1.1457, 1.1441]
    rho = [-27.3346, -25.7891, -22.2512, -21.1365, -35.7771, -13.4613, -37.9248, -38.2988]
    valid = [1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    lines = _lines(list(zip(theta, rho, strict=True)), valid)
    assert float(torch.sin(lines.theta[7] - lines.theta[4])) == -1.0
    point = V.vanishing_point(lines, 383, 512, t(4.0), t(0.0), t(382.0))
    # The same point as with the unused lines' angles moved off the right angle.
    moved = _lines(list(zip([*theta[:4], 2.0, 2.0, 2.0, 2.0], rho, strict=True)), valid)
    reference = V.vanishing_point(moved, 383, 512, t(4.0), t(0.0), t(382.0))
    assert float(point.score) == float(reference.score) == 4.0
    assert math.isfinite(float(point.u)) and math.isfinite(float(point.v))
    assert float(point.u) == float(reference.u) and float(point.v) == float(reference.v)


def _vignetted_sky(c: float, sky: float = 0.8, gamma: float = 2.2, height: int = 120, width: int = 160):
    """A frame of one sky luminance above row 60 and a darker ground below, darkened by 1 − c·ρ²
    and encoded with γ: (frame, v_h, cx, cy)."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    cx, cy = 0.5 * (width - 1) + 3.0, 0.5 * (height - 1) - 2.0
    rho2 = ((u - cx) ** 2 + (v - cy) ** 2) / (0.25 * (height**2 + width**2))
    luminance = np.where(v < 60, sky, 0.15) * (1.0 - c * np.clip(rho2, 0, 1.5))
    frame = np.clip(np.round(255.0 * luminance ** (1.0 / gamma)), 0, 255).astype(np.uint8)
    return np.repeat(frame[..., None], 3, axis=2), 60.0, cx, cy


@pytest.mark.parametrize("c", [0.0, 0.12, 0.3])
def test_the_vignetting_is_measured_from_the_sky(c):
    frame, v_h, cx, cy = _vignetted_sky(c)
    got = V.sky_vignetting(torch.from_numpy(frame), t(v_h), t(cx), t(cy), t(2.2), 0.6, 250.0)
    assert abs(float(got) - c) <= 0.011  # the grid's step is 0.01
    # A sky that clips says nothing of the fall-off: no correction.
    clipped, *_ = _vignetted_sky(c, sky=1.3)
    assert float(V.sky_vignetting(torch.from_numpy(clipped), t(v_h), t(cx), t(cy), t(2.2), 0.6, 250.0)) == 0.0


def test_a_patchy_sky_is_no_vignetting():
    """A cloudy sky (levels varying by about 5 % along its rows, no vignetting) that no fall-off
    1 − c·ρ² makes one level: the best c leaves more than the tolerance, so nothing is corrected,
    where the fall-off alone would have read 0.19 into the clouds."""
    frame, v_h, cx, cy = _vignetted_sky(0.0)
    noise = cv2.GaussianBlur(
        np.random.default_rng(1).standard_normal((120, 160)).astype(np.float32), (0, 0), 4
    )
    patchy = frame.astype(np.float32)
    patchy[:60] *= 1.0 + 0.05 * (noise / noise.std())[:60, :, None]
    patchy = torch.from_numpy(np.clip(np.round(patchy), 0, 255).astype(np.uint8))
    assert float(V.sky_vignetting(patchy, t(v_h), t(cx), t(cy), t(2.2), 0.6, 250.0)) == 0.0
    lenient = V.sky_vignetting(patchy, t(v_h), t(cx), t(cy), t(2.2), 0.6, 250.0, tolerance=1.0)
    assert float(lenient) == pytest.approx(0.19, abs=0.011)


def test_the_vignetting_gain_undoes_the_shading_of_a_column():
    frame, _, cx, cy = _vignetted_sky(0.3)
    plain, *_ = _vignetted_sky(0.0)
    column = 40
    gain = V.vignetting_gain(t(0.3), t(float(column)), 0, 120, t(cx), t(cy), 120, 160, t(2.2))
    undone = frame[:, column, 0].astype(np.float32) * gain.numpy()
    np.testing.assert_allclose(undone, plain[:, column, 0], atol=1.0)  # the 8-bit rounding


def grow_reference(conditions: np.ndarray) -> np.ndarray:
    """Row by row from the bottom: R[v] = C[v] & (R[v+1][u-1] | R[v+1][u] | R[v+1][u+1]), R[H] = 1."""
    height, width = conditions.shape
    region = np.zeros((height, width), bool)
    below = np.ones(width, bool)
    for v in range(height - 1, -1, -1):
        reach = below.copy()
        reach[1:] |= below[:-1]
        reach[:-1] |= below[1:]
        region[v] = conditions[v] & reach
        below = region[v]
    return region


def _serpentine(height, width):
    """A one-pixel corridor winding left and right upwards: a fixed number of rounds cannot follow it."""
    mask = np.zeros((height, width), bool)
    for v in range(height):
        band = (v // 4) % 2
        mask[v, 1:-1] = v % 4 == 0
        mask[v, -2 if band == 0 else 1] = True
    return mask


@pytest.mark.parametrize("case", ["random", "dense", "serpentine", "empty", "full"])
def test_region_growing_matches_a_row_by_row_reference(case):
    rng = np.random.default_rng(len(case))
    shape = (57, 83)
    masks = {
        "random": rng.random(shape) < 0.6,
        "dense": rng.random(shape) < 0.9,
        "serpentine": _serpentine(*shape),
        "empty": np.zeros(shape, bool),
        "full": np.ones(shape, bool),
    }
    conditions = masks[case]
    got = grow_region(torch.from_numpy(conditions.astype(np.float32))).numpy()
    np.testing.assert_array_equal(got > 0.5, grow_reference(conditions))
    assert set(np.unique(got)) <= {0.0, 1.0}


def test_growth_conditions_seed_window_edges_and_steps():
    grey = torch.full((10, 20), 80.0)
    grey[3, 5] = 120.0  # a step from the pixel below
    edges = torch.zeros(10, 20)
    edges[6, 7] = 1.0
    c = V.growth_conditions(grey, edges > 0.5, t(10.0), t(3.0), 2, t(200.0), t(12.0))
    assert c[9].nonzero().reshape(-1).tolist() == list(range(7, 14))  # the seed columns
    assert float(c[6, 7]) == 0.0  # an edge
    assert float(c[3, 5]) == 0.0 and float(c[2, 5]) == 0.0  # 40 levels from the pixel below
    assert float(c[4, 5]) == 1.0 and float(c[5, 5]) == 1.0
    far = V.growth_conditions(grey, edges > 0.5, t(10.0), t(3.0), 2, t(30.0), t(50.0))
    assert float(far[3, 5]) == 0.0 and float(far[4, 5]) == 1.0  # 40 levels from the seed


def test_smoothed_step_blocks_where_pixel_noise_does_not():
    """The step to the pixel below is measured on Deriche's smoothed derivative (`blocking_edges` with
    step_tolerance): pixel noise whose raw row-to-row differences exceed 12 grey levels on a sixteenth of
    the pixels leaves a 300-row column standing, a 40-level step across the road still blocks it."""
    rng = np.random.default_rng(0)
    grey = torch.from_numpy(100.0 + rng.uniform(-8.0, 8.0, (300, 40)).astype(np.float32))
    grey[150:] += 40.0  # darker above: a step of 40 grey levels at row 150
    raw = (grey[1:] - grey[:-1]).abs()
    assert 0.05 < float((raw[:149] >= 12.0).float().mean()) < 0.08  # 1/16 in theory
    edges = V.canny_deriche(grey, 2.0, t(2.0), t(5.0), 4)
    blocking = V.blocking_edges(edges, t(12.0), t(10.0), step_tolerance=t(12.0))
    assert bool(blocking[145:155].all(dim=0).any()) is False  # not every row, but
    assert bool(blocking[145:155].any(dim=0).all())  # every column is blocked at the step
    above, below = blocking[10:140], blocking[160:290]  # the noise: almost nothing blocks
    assert float(above.float().mean()) < 0.01 and float(below.float().mean()) < 0.01

    def bottom_run_top(conditions):  # per column, the first row of its run up from the last row
        rows = torch.arange(1, conditions.shape[0] + 1).reshape(-1, 1).float()
        return ((1.0 - conditions) * rows).amax(dim=0)

    plain = V.growth_conditions(grey, blocking, t(20.0), t(19.0), 4, t(200.0))
    assert float(bottom_run_top(plain).min()) < 160  # no raw step test: columns climb to the step
    raw_test = V.growth_conditions(grey, blocking, t(20.0), t(19.0), 4, t(200.0), t(12.0))
    assert float(bottom_run_top(raw_test).min()) > 200  # the raw test: (15/16)^n, none gets far


def test_widest_band_crosses_the_region():
    region = torch.zeros(30, 40)
    region[:, 5:9] = 1.0  # 4 columns from the top row to the bottom
    region[:, 20:27] = 1.0  # 7 columns ...
    region[12, 23] = 0.0  # ... one of which has a gap: 20..22 and 24..26 remain
    region[10:, 30:39] = 1.0  # wide, but stops at row 10
    band = V.widest_band(region, 2)
    assert (int(band.left), int(band.right), int(band.top), float(band.found)) == (5, 8, 0, 1.0)
    region[:, 12:17] = 1.0
    assert (int(V.widest_band(region, 2).left), int(V.widest_band(region, 2).right)) == (12, 16)
    none = V.widest_band(torch.zeros(30, 40), 2)
    assert float(none.found) == 0.0 and int(none.top) == 29


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_band_of_the_region_is_the_band_of_the_conditions(seed):
    rng = np.random.default_rng(seed)
    conditions = (rng.random((40, 50)) < 0.93).astype(np.float32)
    conditions[:, 20:24] = 1.0
    c = torch.from_numpy(conditions)
    from_region, from_conditions = V.widest_band(grow_region(c), 2), V.widest_band(c, 2)
    assert [int(x) for x in from_region] == [int(x) for x in from_conditions]


@pytest.mark.parametrize("count", [1, 2, 5, 32, 45])
def test_band_profile_is_the_row_median(count):
    grey = torch.from_numpy(np.random.default_rng(count).uniform(0, 255, (12, 60)).astype(np.float32))
    band = V.Band(torch.tensor(3), torch.tensor(3 + count - 1), torch.tensor(0), t(1.0))
    got = V.band_profile(grey, band, 32).numpy()
    used = min(count, 32)
    first = 3 + (count - used) // 2
    values = np.sort(grey.numpy()[:, first : first + used], axis=1)
    np.testing.assert_allclose(got, values[:, (used - 1) // 2], atol=1e-4)


def koschmieder_profile(height, v_h, k, lam, road=70.0, air=230.0):
    """The road's luminance per row by physics' laws: Koschmieder at the flat world's d(v)."""
    d = physics.road_distance(np.arange(height), v_h, lam)
    return physics.koschmieder(road, air, k, d).astype(np.float32)


@pytest.mark.parametrize("k", [0.02, 0.03, 0.06, 0.12])
def test_koschmieder_fit_at_the_true_inflection_recovers_the_law(k):
    height, v_h, lam = 480, 185.3, 1028.6
    profile = torch.from_numpy(koschmieder_profile(height, v_h, k, lam))
    rows = torch.arange(height, dtype=torch.float32)
    fit = V.fit_rows(profile, (rows >= 100).float(), rows, t(v_h))
    v_i = float(physics.inflection_row(k, v_h, lam))
    error, road, airlight = V.koschmieder_fit(fit, t([v_i, v_i + 3.0]))
    assert abs(float(road[0]) - 70) < 0.01 and abs(float(airlight[0]) - 230) < 0.01
    assert float(error[0]) < 1e-4 < float(error[1])  # the true row fits, a row 3 px off does not


@pytest.mark.parametrize("k", [0.02, 0.03, 0.06, 0.12])
def test_inflection_of_a_koschmieder_curve(k):
    height, v_h, lam = 480, 185.3, 1028.6
    profile = torch.from_numpy(koschmieder_profile(height, v_h, k, lam))
    band = V.Band(torch.tensor(300), torch.tensor(310), torch.tensor(0), t(1.0))
    knee = V.inflection(profile, band, t(v_h), 8, 1.5, t(0.05), t(8.0))
    assert float(knee.found) == 1.0 and float(knee.ambiguous) == 0.0
    assert abs(float(knee.row) - float(physics.inflection_row(k, v_h, lam))) < 0.15
    assert abs(float(knee.road) - 70) < 1.0 and abs(float(knee.airlight) - 230) < 0.5
    assert float(knee.error) < 0.05


def test_a_fit_whose_error_has_no_minimum_is_no_inflection_point():
    """A road brightening towards the horizon (a lens's shading, say) under a clipped sky: the fit's
    error keeps falling as the candidate row moves down, and only the rows next to the horizon pass the
    residual test. The kept candidate is then the edge of what passes, not a bend of the profile: no
    inflection point is found, and the result says it is ambiguous (neither fog nor clear air)."""
    height, v_h = 200, 60.0
    v = np.arange(height, dtype=np.float64)
    profile = np.where(v < v_h + 1.0, 255.0, 60.0 + 40.0 * (1.0 - (v - v_h) / (height - v_h)))
    profile[int(v_h)] = 200.0
    band = V.Band(torch.tensor(0), torch.tensor(5), torch.tensor(0), t(1.0))
    args = (band, t(v_h), 8, 1.5, t(0.05), t(8.0))
    knee = V.inflection(
        torch.from_numpy(profile.astype(np.float32)), *args, max_residual=t(0.06), saturated=250.0, grid=24
    )
    assert float(knee.found) == 0.0 and float(knee.ambiguous) == 1.0 and float(knee.row) == 0.0
    # Without the residual test the least error is found far down the road, a minimum of its grid.
    loose = V.inflection(torch.from_numpy(profile.astype(np.float32)), *args, saturated=250.0, grid=24)
    assert float(loose.ambiguous) == 0.0


def test_a_clear_sky_seen_below_the_horizon_is_not_fog():
    """Over a crest the clear sky shows below the horizon: rows at white down to the crest, then the
    far ground. Its rows below fit a Koschmieder curve whose A∞ is below white, but the rows at white
    are left out of the fits only because they say nothing of the curve's shape, not of its level:
    the luminance there is at least white, and that fit falls far below it. With the censored test
    it is no inflection point. A clipped fog (A∞ above white) has its inflection point found with
    the test as without it."""
    height, v_h, lam = 480, 185.3, 1028.6
    band = V.Band(torch.tensor(0), torch.tensor(5), torch.tensor(0), t(1.0))
    args = (band, t(v_h), 8, 1.5, t(0.05), t(8.0))
    kwargs = {"max_residual": t(0.06), "saturated": 250.0, "grid": 24}
    ground = koschmieder_profile(height, v_h, 0.012, lam, air=240.0)  # inflection 6.2 rows below v_h
    ground[: int(v_h) + 12] = 252.0  # the sky down to the crest, 11 rows below the horizon
    ground = torch.from_numpy(ground)
    loose = V.inflection(ground, *args, **kwargs)
    assert float(loose.found) == 1.0  # without the test the far ground is taken for fog
    assert abs(float(loose.row) - float(physics.inflection_row(0.012, v_h, lam))) < 0.5
    assert float(V.inflection(ground, *args, **kwargs, censored_shortfall=0.3).found) == 0.0
    for k in (0.03, 0.06):
        fog = torch.from_numpy(koschmieder_profile(height, v_h, k, lam, air=300.0).clip(0.0, 255.0))
        without = V.inflection(fog, *args, **kwargs)
        with_test = V.inflection(fog, *args, **kwargs, censored_shortfall=0.3)
        assert float(with_test.found) == float(without.found) == 1.0
        assert float(with_test.row) == float(without.row)
        assert abs(float(with_test.row) - float(physics.inflection_row(k, v_h, lam))) < 0.5


def test_inflection_without_band_or_slope_is_not_found():
    flat = torch.full((100,), 90.0)
    band = V.Band(torch.tensor(0), torch.tensor(5), torch.tensor(0), t(1.0))
    assert float(V.inflection(flat, band, t(40.0), 8, 1.5, t(0.05), t(8.0)).found) == 0.0
    curve = torch.from_numpy(koschmieder_profile(100, 40.0, 0.05, 400.0))
    knee = V.inflection(curve, band._replace(found=t(0.0)), t(40.0), 8, 1.5, t(0.05), t(8.0))
    assert float(knee.found) == 0.0 and float(knee.row) == 0.0


@pytest.mark.parametrize("v_h", [150.0, 180.0, 240.0, 262.5])
def test_lambda_from_horizon_is_physics_lambda_at_the_horizon_pitch(v_h):
    c = DEFAULT_CAMERA
    got = V.lambda_from_horizon(t(v_h), t(c.focal_px), t(c.cy), t(c.mount_height_m))
    expected = physics.lam(c.focal_px, c.mount_height_m, physics.pitch_from_horizon(c.cy, c.focal_px, v_h))
    assert abs(float(got) / expected - 1) < 1e-6


@pytest.mark.parametrize(("v_h", "v_i"), [(180.0, 197.5), (150.0, 151.25), (240.0, 300.0)])
def test_visibility_from_rows_is_physics_k_and_d_vis(v_h, v_i):
    c = DEFAULT_CAMERA
    camera = (t(c.focal_px), t(c.cy), t(c.mount_height_m))
    fog, k, d_vis = V.visibility_from_rows(t(v_i), t(v_h), *camera, t(1.0))
    lam = physics.lam(c.focal_px, c.mount_height_m, physics.pitch_from_horizon(c.cy, c.focal_px, v_h))
    assert bool(fog)
    assert abs(float(k) / physics.extinction_from_inflection(v_i, v_h, lam) - 1) < 1e-6
    assert abs(float(d_vis) / physics.visibility_from_separation(v_i - v_h, lam) - 1) < 1e-6


def test_visibility_from_rows_without_fog_is_infinite():
    v_h = 180.0
    fog, k, d_vis = V.visibility_from_rows(t(170.0), t(v_h), t(760.0), t(240.0), t(1.35), t(1.0))
    assert not bool(fog) and float(k) == 0.0 and math.isinf(float(d_vis))


@pytest.mark.parametrize("name", ["black", "grey", "noise"])
def test_frames_without_road_give_finite_outputs(name):
    rng = np.random.default_rng(1)
    frame = {
        "black": np.zeros((120, 160, 3), np.uint8),
        "grey": np.full((120, 160, 3), 128, np.uint8),
        "noise": rng.integers(0, 256, (120, 160, 3), dtype=np.uint8),
    }[name]
    with torch.no_grad():
        result = Visibility()(torch.from_numpy(frame), *camera_tensors())
    for field, value in result._asdict().items():
        if value.dtype.is_floating_point and field != "d_vis":
            assert bool(torch.isfinite(value).all()), field
    assert not bool(result.fog) and not math.isnan(float(result.d_vis))


def _drive_results(k, frames):
    drive = SynthDrive(DEFAULT_CAMERA, k, 60, seed=5)
    module = Visibility().eval()
    out = []
    for i in frames:
        rgb, truth = drive.render(i)
        with torch.no_grad():
            out.append((module(torch.from_numpy(rgb), *camera_tensors()), truth))
    return out


def test_foggy_drive_horizon_and_visibility():
    # Frame 35 has lines on both sides of the road; on frame 0 only the right side's lines have the
    # votes (they lean the same way and propose no vanishing point): the calibrated horizon.
    for (result, truth), vp_lines in zip(_drive_results(0.03, (0, 35)), (0, 6), strict=True):
        assert float(result.vp_score) == vp_lines
        assert abs(float(result.v_h) - truth["v_h"]) < 3.0
        assert bool(result.valid) and bool(result.fog)
        assert abs(float(result.d_vis) / truth["visibility_m"] - 1) < 0.15
        assert abs(float(result.k) / truth["k"] - 1) < 0.15
        assert float(result.band[0]) <= DEFAULT_CAMERA.cx + 64 and float(result.band[1]) >= float(
            result.band[0]
        )


def test_clear_drive_has_no_fog():
    for result, truth in _drive_results(0.0, (0, 30)):
        assert abs(float(result.v_h) - truth["v_h"]) < 3.0
        assert not bool(result.fog) or float(result.d_vis) > 1000.0


def test_bridge_markings_climbs_over_transverse_edges_not_along_a_lane_line():
    region = torch.ones(40, 20)
    region[20:23, :] = 0.0  # a transverse marking's edge, 3 rows, across every column
    region[8:10, :] = 0.0  # and its far edge, 2 rows
    region[5:31, 15] = 0.0  # a lane line's edge running up the image: 26 rows of one column
    region[28:35, 17:] = 0.0  # 7 rows: more than the gap bridged
    assert float(V.widest_band(region, 2).found) == 1.0 and int(V.widest_band(region, 2).top) > 20
    bridged = V.bridge_markings(region, 6)
    assert bool((bridged >= region).all())
    assert bool((bridged[20:23, :15] == 1.0).all()) and bool((bridged[8:10, :15] == 1.0).all())
    assert bool((bridged[5:31, 15] == 0.0).all()) and bool((bridged[28:35, 17:] == 0.0).all())
    band = V.widest_band(bridged, 2)
    assert (int(band.left), int(band.right), int(band.top)) == (0, 14, 0)


def test_marking_rows_are_the_rows_brighter_than_the_road_above_them():
    road = koschmieder_profile(60, 5.0, 0.05, 400.0)
    marked = road.copy()
    marked[40:45] = 220.0  # a marking's rows near the camera
    marked[40:45] = np.maximum(marked[40:45], road[39] + 20.0)
    marked[2] = 60.0  # above the horizon: not a road row
    marking, unmarked = V.marking_rows(torch.from_numpy(marked), t(5.0), t(10.0))
    assert np.flatnonzero(marking.numpy()).tolist() == list(range(40, 45))
    np.testing.assert_allclose(unmarked.numpy()[40:45], road[39], atol=1e-4)
    clean, same = V.marking_rows(torch.from_numpy(road), t(5.0), t(10.0))
    assert float(clean.sum()) == 0.0 and np.array_equal(same.numpy(), road)


@pytest.mark.parametrize("k", [0.03, 0.06])
def test_band_climbs_over_transverse_markings(k):
    frame = torch.from_numpy(painted_across(SynthDrive(DEFAULT_CAMERA, k, 30, seed=7).render(5)[0]))
    cam = camera_tensors()
    with torch.no_grad():
        stopped = V.estimate_visibility(frame, *cam, hyper=V.Hyper(bridge_gap=0))
        bridged = V.estimate_visibility(frame, *cam)
    assert not bool(stopped.valid) and int(stopped.band_top) > 300  # the stop line's edges stop it
    assert bool(bridged.valid) and int(bridged.band_top) < float(bridged.v_h)
    assert abs(float(bridged.d_vis) / (3.0 / k) - 1.0) < 0.03


def _occluded_fog_frame():
    """A flat-world fog frame (100 m) and the same frame with a low-contrast object (a vehicle far
    into the fog: soft edges that do not block the band) over the band's left and central columns,
    straddling the inflection row; the clean frame's estimate."""
    rgb, truth = SynthDrive(DEFAULT_CAMERA, 0.03, 30, seed=7).render(5)
    with torch.no_grad():
        clean = V.estimate_visibility(torch.from_numpy(rgb), *camera_tensors())
    left, right = (int(c) for c in clean.band)
    v_i = int(float(clean.v_i))
    mask = np.zeros(rgb.shape[:2], np.float32)
    mask[v_i - 12 : v_i + 25, left - 10 : left + int(0.6 * (right - left + 1))] = 1.0
    mask = cv2.GaussianBlur(mask, (0, 0), 2.0)[..., None]
    level = rgb[v_i - 12, left:right].mean() - 20.0
    occluded = np.clip(rgb * (1.0 - mask) + level * mask, 0, 255).astype(np.uint8)
    return torch.from_numpy(occluded), truth, clean


def test_a_soft_object_over_part_of_the_band_leaves_the_inflection_row_to_the_other_windows():
    # The object bends the central window's profile; the right-hand window's fit is the better one
    # and keeps the row.
    occluded, truth, clean = _occluded_fog_frame()
    cam = camera_tensors()
    with torch.no_grad():
        central = V.estimate_visibility(occluded, *cam, hyper=V.Hyper(band_windows=1))
        windows = V.estimate_visibility(occluded, *cam)
    assert abs(float(clean.d_vis) / truth["visibility_m"] - 1.0) < 0.02
    assert bool(central.valid) and float(central.d_vis) / truth["visibility_m"] < 0.85
    assert bool(windows.valid) and abs(float(windows.d_vis) / truth["visibility_m"] - 1.0) < 0.02
    assert float(windows.fit_error) < 0.2 * float(central.fit_error)
    assert [int(c) for c in windows.band] == [int(c) for c in central.band]  # the band's columns


def test_a_clipped_fog_keeps_the_central_windows_fit():
    # With the clipping level under the fog's near the horizon, the band's rows there count as
    # clipped: the fits are then degenerate and the windows do not compete.
    occluded, _, clean = _occluded_fog_frame()
    fog_level = float(
        occluded[int(float(clean.v_h)) + 2, int(clean.band[0]) : int(clean.band[1])].float().mean()
    )
    cam = camera_tensors()
    with torch.no_grad():
        central, windows = (
            V.estimate_visibility(occluded, *cam, hyper=V.Hyper(band_windows=n, saturated=fog_level - 3.0))
            for n in (1, 3)
        )
    assert bool(central.valid)
    for name in ("v_i", "fit_error", "road", "airlight", "d_vis", "profile"):  # to float rounding
        torch.testing.assert_close(getattr(windows, name), getattr(central, name), rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize("windows", [0, 2])
def test_band_windows_is_a_positive_odd_count(windows):
    with pytest.raises(ValueError, match="band_windows"):
        Visibility(band_windows=windows)
