"""Shadows told from low-contrast garments: kept texture (one view) and the floor test (across views)."""

import numpy as np
import pytest
from scipy import ndimage

from pipeline.observe import silhouette as S
from pipeline.observe.colour import rgb_to_lab
from pipeline.observe.shadows import FloorMaps, confirm_shadows, occupied_rays
from pipeline.synth.cameras import RingRig


def _srgb(linear):
    return np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * np.power(linear, 1 / 2.4) - 0.055)


def _linear(srgb):
    return np.where(srgb <= 0.04045, srgb / 12.92, np.power((srgb + 0.055) / 1.055, 2.4))


def _grey_floor_scene(h=90, w=120):
    """A light grey floor with a fine texture, a grey-blue leg on it (flat, 25 % darker: what the
    earlier rule took for a shadow), and a real cast shadow (the floor's light times 0.5)."""
    rng = np.random.default_rng(3)
    grain = ndimage.gaussian_filter(rng.normal(0, 1, (h, w)), 1.0)
    grey = 0.62 + 0.12 * grain / grain.std()
    plate = np.clip(np.stack([grey, grey, grey * 1.01], -1), 0, 1)
    yy, xx = np.mgrid[:h, :w]
    leg = (np.abs(xx - 40) < 8) & (yy > 15) & (yy < 80)
    shadow = (xx > 60) & (xx < 105) & (yy > 55) & (yy < 80)
    img = plate.copy()
    img[leg] = _srgb(_linear(np.array([0.60, 0.61, 0.64])) * 0.55)  # a flat garment, shaded
    img[shadow] = _srgb(_linear(plate[shadow]) * 0.5)  # the floor under less light
    noise = rng.normal(0, 1.5 / 255, img.shape)
    return np.clip(img + noise, 0, 1), plate, leg, shadow


def test_texture_rule_keeps_a_grey_leg_the_lightness_rule_removed():
    img, plate, leg, shadow = _grey_floor_scene()
    il, bl = rgb_to_lab(img), rgb_to_lab(plate)
    old = S.classify(il, bl, S.BackgroundConfig(shadow_rule="lightness", threshold=12.0, noise_factor=0.0))
    new = S.classify(il, bl, S.BackgroundConfig())
    assert (old.foreground & leg).sum() / leg.sum() < 0.1  # issue 15: the leg taken for shade (or plate)
    assert (new.foreground & leg).sum() / leg.sum() > 0.75  # (grain pixels the leg matches are plate)
    assert (new.shadow & shadow).sum() / shadow.sum() > 0.95  # the cast shadow still goes
    assert (new.foreground & shadow).sum() / shadow.sum() < 0.03
    # after clean-up: the leg whole, nothing of the shadow
    m = S.subtract_background(img, plate)
    assert (m & leg).sum() / leg.sum() > 0.8 and (m & shadow).sum() == 0  # edges: the floor test's part
    assert 0.3 < new.shadow_fraction < 0.8  # the report: share of changed pixels taken as shadow


def test_threshold_follows_the_camera_noise():
    img, plate, leg, _ = _grey_floor_scene()
    noisy = np.clip(img + np.random.default_rng(0).normal(0, 6 / 255, img.shape), 0, 1)
    quiet = S.classify(rgb_to_lab(img), rgb_to_lab(plate), S.BackgroundConfig())
    loud = S.classify(rgb_to_lab(noisy), rgb_to_lab(plate), S.BackgroundConfig())
    assert loud.noise > 2 * quiet.noise and loud.threshold > quiet.threshold
    assert quiet.threshold == S.BackgroundConfig().threshold  # the floor of the adaptive threshold
    with pytest.raises(S.InputError, match="shadow_rule"):
        S.BackgroundConfig(shadow_rule="chroma")


def _floor_pixels(cam, inside):
    """(H, W) bool: pixels of ``cam`` whose ray meets z = 0 at a point where ``inside(xy)``."""
    w, h = cam.size
    yy, xx = np.mgrid[0:h, 0:w]
    o, d = cam.back_project_rays(np.stack([xx, yy], -1).astype(float))
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -o[..., 2] / d[..., 2]
    p = o + np.where(s > 0, s, np.nan)[..., None] * d
    return inside(p[..., :2]) & (s > 0)


def _box_pixels(cam, lo, hi, shape, step=0.01):
    """(H, W) bool: the pixels of ``cam`` that see the box ``lo <= xyz <= hi`` (metres)."""
    axes = [np.arange(a, b + step / 2, step) for a, b in zip(lo, hi, strict=True)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    uv, depth = cam.project_with_depth(pts)
    q = np.rint(uv[depth > 0]).astype(int)
    q = q[(q[:, 0] >= 0) & (q[:, 0] < shape[1]) & (q[:, 1] >= 0) & (q[:, 1] < shape[0])]
    m = np.zeros(shape, bool)
    m[q[:, 1], q[:, 0]] = True
    return m


def test_floor_test_keeps_a_real_shadow_and_rejects_a_leg_on_a_flat_floor():
    cams = RingRig(count=3, size=(160, 120)).cameras()
    floor = FloorMaps.from_cameras(cams)
    shape = (120, 160)
    disc = [_floor_pixels(c, lambda xy: np.hypot(xy[..., 0] - 0.6, xy[..., 1]) < 0.4) for c in cams]
    # a leg: a 0.12 m column, 0.9 m high, standing at (-0.5, 0); view 0 takes it for darkened floor
    # (flat grey on flat grey), the other views see it as performer
    legs = [_box_pixels(c, (-0.56, -0.06, 0.0), (-0.44, 0.06, 0.9), shape) for c in cams]
    leg = legs[0] & ~disc[0] & floor.on_floor[0]  # (its top may be seen against the far wall)

    def views_with(body_in_others: bool):
        views = []
        for v in range(3):
            shadow = disc[v] | (leg if v == 0 else False)
            fg = legs[v] & ~shadow if (v and body_in_others) else np.zeros(shape, bool)
            ratio = np.where(shadow, 0.7, 1.0).astype(np.float32)
            views.append(S.Classified(fg, shadow, ~shadow & ~fg, ratio, np.zeros(shape, bool), 6.0, 1.0))
        return views

    assert leg.sum() > 30, "the leg is seen against the floor"
    out = confirm_shadows(views_with(True), floor)
    for v in range(3):
        assert out[v].shadow[disc[v]].mean() > 0.95  # a shadow on the floor: every view agrees
    # (a pixel or two where the column meets the floor may stay shadow: the ray's samples there
    # lie below the column's foot)
    assert out[0].foreground[leg].mean() > 0.97 and out[0].shadow[leg].mean() < 0.03
    # the same darkening with nothing standing there in the other views (their visual hull is
    # empty on its rays): a change of the floor only view 0 sees (a reflection), not the performer
    out = confirm_shadows(views_with(False), floor)
    assert out[0].shadow[leg].mean() > 0.95 and not out[0].foreground[leg].any()
    # a flat candidate that no other view can confirm (its floor point hidden) is the performer
    hidden = [
        S.Classified(
            np.zeros(shape, bool),
            leg,
            np.zeros(shape, bool),
            np.full(shape, 0.7, np.float32),
            np.zeros(shape, bool),
            6.0,
            1.0,
        )
    ] + [
        S.Classified(
            np.ones(shape, bool),
            np.zeros(shape, bool),
            np.zeros(shape, bool),
            np.ones(shape, np.float32),
            np.zeros(shape, bool),
            6.0,
            1.0,
        )
        for _ in range(2)
    ]
    assert confirm_shadows(hidden, floor)[0].foreground[leg].all()


def test_occupied_rays_is_the_visual_hull_along_a_ray():
    """Rays of view 0 through a box standing on the floor are occupied (the other views see the
    box there); rays to the floor beside it are not, even where one other view's silhouette
    crosses the ray's image (a point must be inside every view that sees it)."""
    cams = RingRig(count=4, size=(160, 120)).cameras()
    floor = FloorMaps.from_cameras(cams)
    shape = (120, 160)
    lo, hi = (-0.15, -0.15, 0.0), (0.15, 0.15, 1.7)
    solid = [ndimage.binary_dilation(_box_pixels(c, lo, hi, shape)) for c in cams]
    seen = _box_pixels(cams[0], lo, hi, shape) & floor.on_floor[0]  # (not: the box against the wall)
    r = lambda xy: np.hypot(xy[..., 0], xy[..., 1])  # noqa: E731
    beside = _floor_pixels(cams[0], lambda xy: (r(xy) > 0.6) & (r(xy) < 1.5))
    beside &= ~ndimage.binary_dilation(seen, iterations=3)
    none = np.array([], np.int64)
    assert occupied_rays([np.flatnonzero(seen), none, none, none], solid, floor)[0].mean() > 0.97
    far = np.flatnonzero(beside)
    occ = occupied_rays([far, none, none, none], solid, floor)[0]
    # the rays whose image in view 1 crosses the box (views 2 and 3 made solid everywhere)
    everywhere = np.ones(shape, bool)
    crossing = occupied_rays([far, none, none, none], [solid[0], solid[1], everywhere, everywhere], floor)[0]
    assert len(far) > 500 and crossing.sum() > 20
    assert occ.mean() < 0.05 and occ[crossing].mean() < 0.1


def test_a_view_where_the_performer_hides_the_floor_point_does_not_vote():
    """A textured shadow candidate in view 0 whose floor point the other views see covered by the
    performer (a dark shoe standing in a shadow ring: the ring's dilation reaches the shoe's edge,
    and the shoe's ratio is not the shadow's) stays shadow: the hidden views do not vote against it."""
    cams = RingRig(count=3, size=(160, 120)).cameras()
    floor = FloorMaps.from_cameras(cams)
    shape = (120, 160)
    r = lambda xy: np.hypot(xy[..., 0] - 0.3, xy[..., 1])  # noqa: E731
    spot = [_floor_pixels(c, lambda xy: r(xy) < 0.25) for c in cams]
    ring = [_floor_pixels(c, lambda xy: (r(xy) >= 0.25) & (r(xy) < 0.4)) for c in cams]
    textured = np.ones(shape, bool)
    ratio0 = np.where(spot[0], 0.7, 1.0).astype(np.float32)
    views = [S.Classified(np.zeros(shape, bool), spot[0], ~spot[0], ratio0, textured, 6.0, 1.0)]
    for v in (1, 2):
        ratio = np.where(spot[v], 0.3, np.where(ring[v], 0.7, 1.0)).astype(np.float32)
        views.append(S.Classified(spot[v], ring[v], ~spot[v] & ~ring[v], ratio, textured, 6.0, 1.0))
    assert spot[0].sum() > 50
    out = confirm_shadows(views, floor)
    assert out[0].shadow[spot[0]].mean() > 0.97


def test_hull_checked_fill_drops_filled_floor_the_other_views_see_clear():
    """Pixels the clean-up added on the floor stay where the other views' silhouettes leave room for
    a body on their rays (on a box standing there) and go where those views see the floor clear."""
    from pipeline.observe.shadows import hull_checked_fill

    cams = RingRig(count=4, size=(160, 120)).cameras()
    floor = FloorMaps.from_cameras(cams)
    shape = (120, 160)
    lo, hi = (-0.15, -0.15, 0.0), (0.15, 0.15, 1.7)
    boxes = [_box_pixels(c, lo, hi, shape) for c in cams]
    r = lambda xy: np.hypot(xy[..., 0], xy[..., 1])  # noqa: E731
    patch = _floor_pixels(cams[0], lambda xy: (r(xy) > 0.7) & (r(xy) < 1.0))
    patch &= ~ndimage.binary_dilation(boxes[0], iterations=4)
    hole = ndimage.binary_erosion(boxes[0], iterations=3) & floor.on_floor[0]
    hole = hole & (np.arange(shape[1])[None, :] % 4 == 0)  # thin stripes of the box left out
    masks = [boxes[0] | patch] + boxes[1:]
    views = []
    for v in range(4):
        fg = boxes[v] & ~hole if v == 0 else boxes[v]
        views.append(S.Classified(fg, np.zeros(shape, bool), ~masks[v], np.ones(shape, np.float32),
                                  np.zeros(shape, bool), 6.0, 1.0))
    assert patch.sum() > 100 and hole.sum() > 20
    out = hull_checked_fill(masks, views, floor)
    assert not out[0][patch].any()
    assert out[0][hole].all() and out[0][boxes[0]].all()
    for v in range(1, 4):
        assert (out[v] == masks[v]).all()
