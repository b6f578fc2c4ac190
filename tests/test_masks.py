"""ROI and interference masks: analytic polygons, the empty tracking area, mask files."""

import cv2
import numpy as np
import pytest

from vreelab.camera import Camera, load_cameras, load_mask, mask_for_camera, save_cameras, save_mask
from vreelab.optical import apply_mask, combine_masks, interference_mask, roi_mask
from vreelab.sources.frame import Frame
from vreelab.sources.simulator import SimulatedWall


def centres_inside(polygon, width, height):
    """Even-odd test of every pixel centre against the polygon, by brute force."""
    rows, cols = np.mgrid[0:height, 0:width].astype(float)
    inside = np.zeros((height, width), bool)
    x0, y0 = np.asarray(polygon, float).T
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    for a, b, c, d in zip(x0, y0, x1, y1, strict=True):
        if b == d:
            continue
        crosses = (rows >= min(b, d)) & (rows < max(b, d))
        x_cross = a + (rows - b) * (c - a) / (d - b)
        inside ^= crosses & (cols < x_cross)
    return inside


# --- ROI -------------------------------------------------------------------------------------

def test_roi_rectangle_is_exactly_the_pixels_whose_centres_it_holds():
    mask = roi_mask((120, 80), [(10.5, 20.5), (100.5, 20.5), (100.5, 50.5), (10.5, 50.5)])
    assert mask.shape == (80, 120)  # (height, width) from (width, height)
    expected = np.zeros((80, 120), bool)
    expected[21:51, 11:101] = True
    np.testing.assert_array_equal(mask, expected)
    # Corners on pixel centres: the left and top edges are in, the right and bottom ones out.
    mask = roi_mask((120, 80), [(10, 20), (100, 20), (100, 50), (10, 50)])
    expected = np.zeros((80, 120), bool)
    expected[20:50, 10:100] = True
    np.testing.assert_array_equal(mask, expected)


def test_roi_polygons_match_the_even_odd_rule():
    rng = np.random.default_rng(3)
    for k in range(30):
        n = int(rng.integers(3, 9))
        polygon = rng.uniform(-20, 90, (n, 2))
        np.testing.assert_array_equal(roi_mask((70, 50), polygon), centres_inside(polygon, 70, 50),
                                      err_msg=str(k))
    # An L-shaped tracking area, either direction round: its area in pixels.
    shape = [(0, 0), (40, 0), (40, 10), (10, 10), (10, 30), (0, 30)]
    for polygon in (shape, shape[::-1]):
        assert roi_mask((50, 40), np.array(polygon) - 0.5).sum() == 40 * 10 + 10 * 20


def test_roi_partly_outside_the_image_is_clipped():
    mask = roi_mask((30, 20), [(-100, -100), (15.5, -100), (15.5, 100), (-100, 100)])
    assert mask[:, :16].all() and not mask[:, 16:].any()


def test_roi_bad_arguments():
    for polygon in ([(0, 0), (10, 0)], [(0, 0, 0), (1, 1, 1), (2, 0, 0)], [(0, 0), (np.nan, 0), (5, 5)],
                    "abc", [[0, 0], [1]]):
        with pytest.raises(ValueError, match="polygon"):
            roi_mask((10, 10), polygon)
    for size in ((10,), (0, 10), (10.5, 10), (-3, 4), "ab"):
        with pytest.raises(ValueError, match="image_size"):
            roi_mask(size, [(0, 0), (5, 0), (5, 5)])


# --- interference ----------------------------------------------------------------------------

def test_interference_mask_is_the_dilated_union_inverted():
    frames = [np.zeros((30, 40), np.uint8) for _ in range(3)]
    frames[0][5, 7] = 200
    frames[2][20, 30] = 100
    frames[1][12, 12] = 20  # below the threshold: not interference
    consumed = []

    def lazily():
        for k, frame in enumerate(frames):
            consumed.append(k)
            yield frame

    mask = interference_mask(lazily(), threshold_dn=32, dilate_px=3)
    assert consumed == [0, 1, 2]
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7)).astype(bool)
    expected = np.ones((30, 40), bool)
    expected[2:9, 4:11] &= ~disc
    expected[17:24, 27:34] &= ~disc
    np.testing.assert_array_equal(mask, expected)
    assert mask[12, 12]
    undilated = interference_mask(iter(frames), threshold_dn=32, dilate_px=0)
    assert (~undilated).sum() == 2 and not undilated[5, 7] and not undilated[20, 30]


def test_interference_mask_accepts_frames_and_checks_them():
    frames = [Frame("cam", k, k / 30, np.zeros((10, 12), np.uint8)) for k in range(4)]
    frames[1].image[3, 4] = 255
    mask = interference_mask(frames, dilate_px=1)
    assert (~mask).sum() == cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3)).sum() == 5
    bad = [np.zeros((10, 12), np.uint8), np.zeros((10, 12), np.uint8), np.zeros((10, 13), np.uint8)]
    with pytest.raises(ValueError, match=r"frames\[2\]"):
        interference_mask(iter(bad))
    with pytest.raises(ValueError, match=r"frames\[0\]"):
        interference_mask([np.zeros((10, 12, 3), np.uint8)])
    with pytest.raises(ValueError, match="frames"):
        interference_mask(iter([]))
    with pytest.raises(ValueError, match="dilate_px"):
        interference_mask(frames, dilate_px=-1)


def test_interference_mask_of_the_simulated_empty_area_covers_every_spot():
    empty = SimulatedWall("empty", seconds=2, seed=4)
    for camera in ("left-high", "right-low"):
        mask = interference_mask(empty.frames([camera]))  # a generator of Frames, all 60 of them
        spots = empty.renderers[camera].interference
        assert len(spots) == 3
        rows, cols = np.mgrid[0:mask.shape[0], 0:mask.shape[1]]
        covered = np.zeros(mask.shape, bool)
        for spot in spots:
            x, y = spot.center_px
            distance = np.hypot(cols - x, rows - y)
            assert not mask[distance <= spot.radius_px].any()  # the spot's disc is masked
            covered |= distance <= spot.radius_px + 6
        assert mask[~covered].all()  # nothing else is
        assert (~mask).mean() < 0.001


# --- combining, applying -------------------------------------------------------------------

def test_combine_and_apply():
    roi = roi_mask((8, 6), [(1, 1), (7, 1), (7, 5), (1, 5)])
    interference = np.ones((6, 8), bool)
    interference[2, 3] = False
    both = combine_masks(roi, None, interference)
    np.testing.assert_array_equal(both, roi & interference)
    assert both is not roi
    image = np.arange(48, dtype=np.uint8).reshape(6, 8) + 1
    out = apply_mask(image, both)
    assert out[2, 3] == 0 and out[0, 0] == 0 and out[1, 1] == image[1, 1]
    assert image[2, 3] != 0  # a copy
    colour = apply_mask(np.dstack([image] * 3), both)
    assert np.all(colour[2, 3] == 0) and np.all(colour[1, 1] == image[1, 1])
    with pytest.raises(ValueError, match=r"masks\[1\]"):
        combine_masks(roi, np.ones((6, 9), bool))
    with pytest.raises(ValueError, match=r"masks\[0\]"):
        combine_masks(np.ones((6, 8), np.uint8))
    with pytest.raises(ValueError, match="masks"):
        combine_masks()
    with pytest.raises(ValueError, match="mask"):
        apply_mask(image, np.ones((5, 8), bool))


# --- files ---------------------------------------------------------------------------------

def test_mask_file_round_trip(tmp_path):
    mask = np.random.default_rng(0).random((48, 64)) > 0.3
    path = tmp_path / "left-high.png"
    save_mask(path, mask)
    stored = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert stored.dtype == np.uint8 and set(np.unique(stored)) == {0, 255}
    np.testing.assert_array_equal(load_mask(path), mask)
    np.testing.assert_array_equal(load_mask(path, image_size=(64, 48)), mask)
    # A grey PNG saved as three equal channels is the same mask.
    cv2.imwrite(str(tmp_path / "rgb.png"), np.dstack([stored] * 3))
    np.testing.assert_array_equal(load_mask(tmp_path / "rgb.png"), mask)


def test_bad_mask_files_name_the_file(tmp_path):
    good = tmp_path / "good.png"
    save_mask(good, np.ones((10, 20), bool))
    with pytest.raises(ValueError, match=r"good\.png"):
        load_mask(good, image_size=(10, 20))  # (width, height) swapped
    grey = tmp_path / "grey.png"
    cv2.imwrite(str(grey), np.full((10, 20), 128, np.uint8))
    with pytest.raises(ValueError, match=r"grey\.png.*binary"):
        load_mask(grey)
    colour = tmp_path / "colour.png"
    cv2.imwrite(str(colour), np.dstack([np.zeros((4, 4), np.uint8), np.full((4, 4), 255, np.uint8),
                                        np.zeros((4, 4), np.uint8)]))
    with pytest.raises(ValueError, match=r"colour\.png"):
        load_mask(colour)
    deep = tmp_path / "deep.png"
    cv2.imwrite(str(deep), np.full((4, 4), 65535, np.uint16))
    with pytest.raises(ValueError, match=r"deep\.png"):
        load_mask(deep)
    garbage = tmp_path / "garbage.png"
    garbage.write_bytes(b"not a png at all")
    with pytest.raises(ValueError, match=r"garbage\.png"):
        load_mask(garbage)
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.png"):
        load_mask(tmp_path / "empty.png")
    with pytest.raises(ValueError, match=r"missing\.png"):
        load_mask(tmp_path / "missing.png")
    with pytest.raises(ValueError, match=r"mask\.jpg"):
        save_mask(tmp_path / "mask.jpg", np.ones((4, 4), bool))
    with pytest.raises(ValueError, match="mask"):
        save_mask(tmp_path / "m.png", np.ones((4, 4), np.uint8))


def test_mask_named_in_the_camera_file(tmp_path):
    K = [[800.0, 0.0, 31.5], [0.0, 800.0, 23.5], [0.0, 0.0, 1.0]]
    cameras = [Camera("left-high", K, np.zeros(5), (64, 48), extra={"mask": "left-high.png"}),
               Camera("left-low", K, np.zeros(5), (64, 48))]
    cameras_file = tmp_path / "cameras.json"
    save_cameras(cameras_file, cameras)
    mask = roi_mask((64, 48), [(5, 5), (60, 5), (60, 40), (5, 40)])
    save_mask(tmp_path / "left-high.png", mask)
    loaded = load_cameras(cameras_file)
    assert loaded[0].extra == {"mask": "left-high.png"}
    np.testing.assert_array_equal(mask_for_camera(loaded[0], cameras_file), mask)
    assert mask_for_camera(loaded[1], cameras_file) is None
    # A mask of the wrong size, a missing file, a field that is not a name.
    save_mask(tmp_path / "left-high.png", np.ones((64, 48), bool))
    with pytest.raises(ValueError, match=r"left-high\.png"):
        mask_for_camera(loaded[0], cameras_file)
    (tmp_path / "left-high.png").unlink()
    with pytest.raises(ValueError, match=r"left-high\.png"):
        mask_for_camera(loaded[0], cameras_file)
    odd = Camera("odd", K, np.zeros(5), (64, 48), extra={"mask": 3})
    with pytest.raises(ValueError, match=r"odd.*mask"):
        mask_for_camera(odd, cameras_file)
