"""Crop features: HOG and flow descriptors, codebooks, step histograms."""

import dataclasses

import numpy as np
import pytest

from stare.vision.features import Codebook, CropFeatures, FeatureConfig, StepHistograms

CONFIG = FeatureConfig(hog_words=4, flow_words=3)


def texture(seed=0, size=128):
    """A smooth random texture (Farneback needs structure larger than a pixel)."""
    import cv2

    rng = np.random.default_rng(seed)
    small = rng.integers(0, 255, (size // 8, size // 8), dtype=np.uint8)
    return cv2.resize(small, (size, size), interpolation=cv2.INTER_CUBIC)


def flow_part(d, c=CONFIG):
    return d[c.hog_size:c.hog_size + c.flow_size].reshape(c.flow_cells, c.flow_cells,
                                                          c.flow_bins)


def test_descriptor_layout_and_first_crop_has_no_flow():
    f = CropFeatures(CONFIG)
    d = f.update(texture(), 0)
    assert d.shape == (CONFIG.descriptor_size,) and d.dtype == np.float32
    assert d[-1] == 0 and not flow_part(d).any()
    assert d[:CONFIG.hog_size].max() <= 0.2 + 1e-6 and d[:CONFIG.hog_size].sum() > 0


def test_hog_is_contrast_invariant_and_colour_gives_grey():
    f = CropFeatures(CONFIG)
    img = texture(1)
    a = f.update(img, 0)[:CONFIG.hog_size]
    f.reset()
    b = f.update((img // 2).astype(np.uint8), 0)[:CONFIG.hog_size]
    np.testing.assert_allclose(a, b, atol=0.03)
    f.reset()
    c = f.update(np.repeat(img[..., None], 3, axis=2), 0)[:CONFIG.hog_size]
    np.testing.assert_allclose(a, c, atol=1e-5)


def test_flow_orientation_follows_the_motion():
    img = texture(2, 160)
    for dx, dy, expected_deg in ((3, 0, 0), (0, 3, 90), (-3, 0, 180)):
        f = CropFeatures(CONFIG)
        f.update(img[16:144, 16:144], 10)
        moved = np.roll(np.roll(img, dx, axis=1), dy, axis=0)[16:144, 16:144]
        d = f.update(moved, 11)
        assert d[-1] == 1
        bins = flow_part(d).sum(axis=(0, 1))
        # bins are centred at (k + 0.5) * 45 degrees: the motion lies between two bins
        centre = np.angle((bins * np.exp(1j * np.deg2rad((np.arange(8) + 0.5) * 45))).sum(),
                          deg=True) % 360
        assert min(abs(centre - expected_deg), 360 - abs(centre - expected_deg)) < 20


def test_still_crops_have_no_motion_and_a_gap_breaks_the_flow():
    f = CropFeatures(CONFIG)
    img = texture(3)
    f.update(img, 0)
    still = f.update(img, 1)
    moving = f.update(np.roll(img, 3, axis=1), 2)
    assert still[-1] == 1 and flow_part(still).sum() < 0.1 * flow_part(moving).sum()
    after_gap = f.update(img, 2 + CONFIG.flow_max_gap + 1)
    assert after_gap[-1] == 0


def test_bad_crops_and_frames_are_refused():
    f = CropFeatures(CONFIG)
    f.update(texture(), 5)
    with pytest.raises(ValueError, match="frames must increase"):
        f.update(texture(), 5)
    with pytest.raises(ValueError, match="uint8"):
        f.update(texture().astype(np.float32), 6)
    with pytest.raises(ValueError, match="shape"):
        f.update(np.zeros((4, 4, 2), np.uint8), 6)
    with pytest.raises(TypeError, match="frame_index"):
        f.update(texture(), 6.0)


def test_config_round_trip_and_checks():
    assert FeatureConfig.from_json(CONFIG.to_json()) == CONFIG
    with pytest.raises(ValueError, match="unknown feature setting 'bins'"):
        FeatureConfig.from_json({"bins": 3}, "model.json: features")
    with pytest.raises(ValueError, match="multiple of hog_cells"):
        FeatureConfig(size=30, hog_cells=4)
    with pytest.raises(ValueError, match="window_steps"):
        dataclasses.replace(CONFIG, window_steps=0)


def descriptors(n, seed):
    f = CropFeatures(CONFIG)
    imgs = [np.roll(texture(seed), 2 * i, axis=1) for i in range(n)]
    return np.stack([f.update(im, i) for i, im in enumerate(imgs)])


def test_codebook_histograms_and_sliding_window():
    train = np.concatenate([descriptors(6, s) for s in range(4)])
    book = Codebook.fit(train, CONFIG, seed=0)
    assert book.hog_words.shape == (4, CONFIG.hog_size)
    step = descriptors(5, 9)
    counts = book.counts(step)
    assert counts[:4].sum() == 5 and counts[4:].sum() == 4  # the first crop has no flow
    h = book.histogram([step])
    assert h[:4].sum() == pytest.approx(1) and h[4:].sum() == pytest.approx(1)
    steps = StepHistograms(book, window_steps=2)
    a, b = descriptors(3, 10), descriptors(3, 11)
    np.testing.assert_allclose(steps.update(a), book.histogram([a]))
    np.testing.assert_allclose(steps.update(b), book.histogram([a, b]))
    np.testing.assert_allclose(steps.update(a), book.histogram([b, a]))
    with pytest.raises(ValueError, match="too few"):
        Codebook.fit(train[:2], CONFIG)
    with pytest.raises(ValueError, match="shape"):
        book.counts(np.zeros((2, 5)))


def motion_part(d, c=CONFIG):
    start = c.hog_size + c.flow_size
    return d[start:start + c.motion_size].reshape(c.motion_cells, c.motion_cells, 2)


def test_signed_mean_flow_keeps_the_direction():
    """The orientation words are magnitude-weighted bins; the signed means tell up from
    down directly (mirror-image actions differ in the sign)."""
    img = texture(4, 160)
    means = {}
    for dx, dy in ((3, 0), (-3, 0), (0, 3), (0, -3)):
        f = CropFeatures(CONFIG)
        f.update(img[16:144, 16:144], 0)
        d = f.update(np.roll(np.roll(img, dx, axis=1), dy, axis=0)[16:144, 16:144], 1)
        means[dx, dy] = motion_part(d).mean(axis=(0, 1))  # px per frame of the resized crop
    scale = CONFIG.size / 128
    for (dx, dy), (mx, my) in means.items():
        assert mx == pytest.approx(dx * scale, abs=0.5) and my == pytest.approx(dy * scale,
                                                                               abs=0.5)
    first = CropFeatures(CONFIG).update(img[16:144, 16:144], 0)
    assert not motion_part(first).any()
    off = dataclasses.replace(CONFIG, motion_cells=0)
    assert off.motion_size == 0 and off.descriptor_size == CONFIG.hog_size + CONFIG.flow_size + 1
    with pytest.raises(ValueError, match="motion_cells must be an integer >= 0"):
        dataclasses.replace(CONFIG, motion_cells=-1)
    with pytest.raises(ValueError, match="multiple of motion_cells"):
        dataclasses.replace(CONFIG, motion_cells=5)


def test_step_vector_is_the_histogram_then_the_mean_flow_per_segment():
    train = np.concatenate([descriptors(6, s) for s in range(4)])
    two = dataclasses.replace(CONFIG, segments=2)
    step = descriptors(5, 9)  # crop 0 has no flow; each later one moved 2 px right
    for config in (CONFIG, two):
        book = Codebook.fit(train, config, seed=0)
        v = book.step_vector([step])
        assert v.shape == (config.step_vector_size,)
        np.testing.assert_allclose(v[:config.histogram_size], book.histogram([step]))
        start = config.hog_size + config.flow_size
        motion = step[:, start:start + config.motion_size]
        parts = np.array_split(np.arange(5), config.segments)
        expected = np.concatenate([motion[p][step[p, -1] > 0].mean(axis=0) for p in parts])
        np.testing.assert_allclose(v[config.histogram_size:], expected, rtol=1e-6)
        assert v[config.histogram_size::2].mean() > 0.5  # dx > 0: to the right
    one_crop = Codebook.fit(train, CONFIG, seed=0).step_vector([step[:1]])
    assert not one_crop[CONFIG.histogram_size:].any()  # no flow, no mean flow
