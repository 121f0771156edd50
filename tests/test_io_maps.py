"""Tests of labkit.io.maps: map_server pgm / png + yaml maps in every mode."""

from __future__ import annotations

import doctest
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from numpy.testing import assert_array_equal

import labkit.io.maps
from labkit.errors import InputError, MapFormatError
from labkit.grid import OccupancyGrid
from labkit.io.maps import (
    image_to_occupancy,
    load_map,
    load_map_with_metadata,
    occupancy_to_image,
    read_map_yaml,
    save_map,
)

# ----------------------------------------------------------------------------- oracles


def read_pnm(path: Path) -> np.ndarray:
    """A plain reader of binary PGM (P5) / PPM (P6) with maxval 255, independent of cv2."""
    raw = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        while raw[pos : pos + 1].isspace():
            pos += 1
        if raw[pos : pos + 1] == b"#":  # comment to the end of the line
            pos = raw.index(b"\n", pos) + 1
            continue
        start = pos
        while not raw[pos : pos + 1].isspace():
            pos += 1
        tokens.append(raw[start:pos])
    magic, w, h, maxval = tokens[0], int(tokens[1]), int(tokens[2]), int(tokens[3])
    assert maxval == 255
    channels = {b"P5": 1, b"P6": 3}[magic]
    data = np.frombuffer(raw[pos + 1 : pos + 1 + w * h * channels], dtype=np.uint8)
    return data.reshape(h, w, channels) if channels == 3 else data.reshape(h, w)


def map_server_value(v: float, mode: str, negate: bool, occ_th: float, free_th: float) -> int:
    """map_server's rule for one opaque pixel of mean grey level v (0..255), written plainly."""
    if mode == "raw":
        return int(math.floor(v + 0.5)) if math.floor(v + 0.5) <= 100 else -1
    p = v / 255.0 if negate else (255.0 - v) / 255.0
    if p > occ_th:
        return 100
    if p < free_th:
        return 0
    if mode == "trinary":
        return -1
    return round((p - free_th) / (occ_th - free_th) * 100.0)


def oracle_grid(yaml_path: Path) -> tuple[np.ndarray, dict]:
    """What map_server publishes for a grey or RGB pnm map, pixel value by pixel value."""
    doc = yaml.safe_load(yaml_path.read_text())
    image = read_pnm(yaml_path.parent / doc["image"]).astype(np.float64)
    grey = image.mean(axis=-1) if image.ndim == 3 else image
    levels, inverse = np.unique(grey, return_inverse=True)
    args = (doc.get("mode", "trinary"), bool(doc["negate"]), doc["occupied_thresh"])
    table = np.array([map_server_value(v, *args, doc["free_thresh"]) for v in levels])
    published = table[inverse.reshape(grey.shape)]
    return published[::-1], doc  # image top row first -> grid row 0 at the origin


def test_doctests_pass() -> None:
    """Do the examples in the docstrings of labkit.io.maps run as written?"""
    result = doctest.testmod(labkit.io.maps)
    assert result.attempted >= 5
    assert result.failed == 0


# ----------------------------------------------------------------------------- real maps

REAL_MAPS = [
    "maps/turtlebot3_world/noetic/map.yaml",
    "maps/turtlebot3_world/main/map.yaml",
    "maps/turtlebot3_house/house.yaml",
    "maps/ist_tb3_lab/map.yaml",
    "neato-ros1/maps/mymap.yaml",
    "neato-ros1/maps/ac109_3.yaml",  # a P6 (RGB) image: channels are averaged
    "turtlebot4-ros2/maps/gauntlet.yaml",
    "turtlebot4-ros2/maps/mac_1st_floor_final.yaml",
]


@pytest.mark.real_data
@pytest.mark.parametrize("rel", REAL_MAPS)
def test_real_maps_load_as_map_server_publishes_them(shared_datasets: Path, rel: str) -> None:
    """Does each shared ROS map load exactly as map_server would publish it?"""
    path = shared_datasets / rel
    grid, meta = load_map_with_metadata(path)
    expected, doc = oracle_grid(path)
    assert grid.data.dtype == np.int8
    assert_array_equal(grid.data, expected)
    assert set(np.unique(grid.data).tolist()) <= {-1, 0, 100}
    assert grid.shape == expected.shape
    assert grid.resolution == doc["resolution"]
    assert_array_equal(grid.origin, doc["origin"])
    assert meta.mode == doc.get("mode", "trinary")
    assert meta.image_path == path.parent / doc["image"]


@pytest.mark.real_data
def test_real_map_rows_are_flipped(shared_datasets: Path) -> None:
    """Does a pixel in image row 0 end up in grid row H-1 (and the last row in row 0)?"""
    path = shared_datasets / "maps/turtlebot3_world/noetic/map.yaml"
    image = read_pnm(path.parent / "map.pgm")
    grid = load_map(path)
    h = grid.shape[0]
    lut = {0: 100, 205: -1, 254: 0}
    for r, c in [(0, 0), (0, 383), (383, 0), (100, 200), (190, 180), (250, 31)]:
        assert grid.data[h - 1 - r, c] == lut[int(image[r, c])]
    # the map is not symmetric under the flip, so the test can tell
    assert not np.array_equal(grid.data, grid.data[::-1])


@pytest.mark.real_data
def test_free_thresh_of_a_quarter_reads_unknown_grey_as_free(shared_datasets: Path) -> None:
    """With free_thresh 0.25 (nav2's saver default), is map_saver's grey 205 read as free?"""
    path = shared_datasets / "turtlebot4-ros2/maps/gauntlet.yaml"
    image = read_pnm(path.parent / "gauntlet.pgm")
    grid = load_map(path)
    assert np.any(image == 205)
    assert np.all(grid.data[::-1][image == 205] == 0)  # as map_server does: occ 0.196 < 0.25


@pytest.mark.real_data
@pytest.mark.parametrize(
    "rel", ["maps/turtlebot3_world/noetic/map.yaml", "maps/ist_tb3_lab/map.yaml"]
)
def test_saving_a_real_map_gives_back_map_savers_pixels(
    shared_datasets: Path, tmp_path: Path, rel: str
) -> None:
    """Does saving a loaded map_saver map write the very same pixels again?"""
    path = shared_datasets / rel
    original = read_pnm(path.parent / yaml.safe_load(path.read_text())["image"])
    out = save_map(load_map(path), tmp_path / "copy.yaml")
    assert_array_equal(read_pnm(tmp_path / "copy.pgm"), original)
    assert_array_equal(load_map(out).data, load_map(path).data)


# ----------------------------------------------------------------------------- round trips


def _random_grid(rng: np.random.Generator, values: np.ndarray, shape=(23, 31)) -> OccupancyGrid:
    data = rng.choice(values, size=shape).astype(np.int8)
    return OccupancyGrid(data, 0.037, np.array([-1.25, 3.5, 0.3]))


@pytest.mark.parametrize("negate", [False, True])
def test_trinary_round_trip(rng: np.random.Generator, tmp_path: Path, negate: bool) -> None:
    """Does a trinary grid survive save and load, with map_saver's pixel values?"""
    grid = _random_grid(rng, np.array([-1, 0, 100]))
    yaml_path = save_map(grid, tmp_path / "m.yaml", negate=negate)
    back = load_map(yaml_path)
    assert_array_equal(back.data, grid.data)
    assert back.resolution == grid.resolution
    assert_array_equal(back.origin, grid.origin)
    pixels = read_pnm(tmp_path / "m.pgm")
    lut = {100: 0, 0: 254, -1: 205}
    expected = np.vectorize(lut.get)(grid.data[::-1])
    assert_array_equal(pixels, 255 - expected if negate else expected)
    assert set(np.unique(pixels).tolist()) <= ({1, 50, 255} if negate else {0, 205, 254})


def test_trinary_save_classifies_in_between_values(
    rng: np.random.Generator, tmp_path: Path
) -> None:
    """Are values 1..99 saved as map_saver does (<= 20 free, >= 65 occupied, else unknown)?"""
    grid = OccupancyGrid(np.arange(-1, 101, dtype=np.int8).reshape(1, -1), 0.05)
    back = load_map(save_map(grid, tmp_path / "m.yaml"))
    v = grid.data[0]
    expected = np.where(v < 0, -1, np.where(v <= 20, 0, np.where(v >= 65, 100, -1)))
    assert_array_equal(back.data[0], expected)


@pytest.mark.parametrize("negate", [False, True])
def test_scale_round_trip_is_exact(rng: np.random.Generator, tmp_path: Path, negate: bool) -> None:
    """Does every value -1..100 come back exactly from a scale-mode map (png with alpha)?"""
    values = np.concatenate([np.arange(-1, 101), rng.integers(-1, 101, 4 * 102)])
    grid = OccupancyGrid(rng.permutation(values).reshape(17, 30).astype(np.int8), 0.05)
    yaml_path = save_map(grid, tmp_path / "s.yaml", mode="scale", negate=negate)
    assert (tmp_path / "s.png").is_file()
    assert_array_equal(load_map(yaml_path).data, grid.data)
    bgra = cv2.imread(str(tmp_path / "s.png"), cv2.IMREAD_UNCHANGED)
    assert bgra.shape == (*grid.shape, 4)
    assert_array_equal(bgra[..., 3] == 0, grid.data[::-1] == -1)  # unknown is transparent


def test_scale_values_follow_map_server_rule(tmp_path: Path) -> None:
    """Is each saved scale pixel read back by map_server's plain rule as the saved value?"""
    data = np.arange(0, 101, dtype=np.int8).reshape(1, -1)
    pixels = occupancy_to_image(data, mode="scale")
    for value, grey in zip(data[0], pixels[0, :, 0], strict=True):
        assert map_server_value(float(grey), "scale", False, 0.65, 0.196) == value


def test_raw_round_trip(rng: np.random.Generator, tmp_path: Path) -> None:
    """Does a raw map store each value as its pixel (255 unknown) and read it back?"""
    grid = _random_grid(rng, np.arange(-1, 101))
    yaml_path = save_map(grid, tmp_path / "r.yaml", mode="raw")
    assert_array_equal(load_map(yaml_path).data, grid.data)
    pixels = read_pnm(tmp_path / "r.pgm")
    flipped = grid.data[::-1].astype(int)
    assert_array_equal(pixels, np.where(flipped < 0, 255, flipped))


def test_trinary_png_image_name(rng: np.random.Generator, tmp_path: Path) -> None:
    """Can a trinary map be written as png under a chosen name, into a new folder?"""
    grid = _random_grid(rng, np.array([-1, 0, 100]))
    out = save_map(grid, tmp_path / "new" / "a.yaml", image_name="b.png")
    assert (tmp_path / "new" / "b.png").is_file()
    assert_array_equal(load_map(out).data, grid.data)


def test_saved_yaml_has_map_server_keys(tmp_path: Path) -> None:
    """Does the yaml hold exactly map_server's keys, with the grid's values?"""
    grid = OccupancyGrid(np.zeros((2, 3), np.int8), 0.05, np.array([-10.0, -10.0, 0.0]))
    doc = yaml.safe_load(save_map(grid, tmp_path / "map.yaml").read_text())
    assert doc == {
        "image": "map.pgm",
        "mode": "trinary",
        "resolution": 0.05,
        "origin": [-10.0, -10.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    assert (tmp_path / "map.pgm").read_bytes()[:11] == b"P5\n3 2\n255\n"


# ----------------------------------------------------------------------------- pixel rules


def test_grey_thresholds_at_the_boundaries() -> None:
    """Are trinary thresholds strict, as in map_server, for grey levels around them?"""
    grey = np.arange(256, dtype=np.uint8).reshape(1, -1)
    out = image_to_occupancy(grey, occupied_thresh=0.65, free_thresh=0.196)
    expected = [map_server_value(float(v), "trinary", False, 0.65, 0.196) for v in range(256)]
    assert_array_equal(out[0], expected)
    # exact ties: occ = 51/255 = 0.2 is not < free_thresh 0.2, and 0.2 is not > 0.2
    assert_array_equal(
        image_to_occupancy(np.array([[204]], np.uint8), occupied_thresh=0.2, free_thresh=0.1),
        [[-1]],
    )
    edge = image_to_occupancy(np.array([[204, 205]], np.uint8), free_thresh=0.2)
    assert_array_equal(edge, [[-1, 0]])


def test_alpha_is_averaged_in_trinary_and_means_unknown_in_scale() -> None:
    """Is opacity averaged in as a channel in trinary mode, and transparency -1 in scale?"""
    bgra = np.array([[[254, 254, 254, 255], [254, 254, 254, 0], [0, 0, 0, 128]]], np.uint8)
    assert_array_equal(image_to_occupancy(bgra, "trinary"), [[0, -1, 100]])  # 190.5, 128
    assert_array_equal(image_to_occupancy(bgra, "scale"), [[0, -1, -1]])
    grey_alpha = np.array([[[0, 255], [254, 0]]], np.uint8)
    assert_array_equal(image_to_occupancy(grey_alpha, "scale"), [[100, -1]])


def test_raw_mode_and_sixteen_bit_images() -> None:
    """Does raw mode keep grey levels 0..100, and are 16-bit images scaled by 65535?"""
    grey = np.array([[0, 1, 100, 101, 255]], np.uint8)
    assert_array_equal(image_to_occupancy(grey, "raw"), [[0, 1, 100, -1, -1]])
    sixteen = np.array([[0, 65535, 257 * 205]], np.uint16)
    assert_array_equal(image_to_occupancy(sixteen), [[100, 0, -1]])
    assert_array_equal(image_to_occupancy(sixteen, "raw"), [[0, -1, -1]])


def test_negate_inverts_grey_levels() -> None:
    """With negate, is black free and white occupied?"""
    grey = np.array([[0, 255, 128]], np.uint8)
    assert_array_equal(image_to_occupancy(grey, negate=True), [[0, 100, -1]])


def test_pixel_functions_reject_bad_input() -> None:
    """Is an error raised for float images, bad shapes, unknown modes and bad thresholds?"""
    with pytest.raises(InputError, match="uint8"):
        image_to_occupancy(np.zeros((2, 2)))
    with pytest.raises(InputError, match="shape"):
        image_to_occupancy(np.zeros((2, 2, 5), np.uint8))
    with pytest.raises(InputError, match="mode"):
        image_to_occupancy(np.zeros((2, 2), np.uint8), mode="binary")
    with pytest.raises(InputError, match="free_thresh"):
        image_to_occupancy(
            np.zeros((2, 2), np.uint8), "scale", occupied_thresh=0.3, free_thresh=0.3
        )
    with pytest.raises(InputError, match="negate"):
        occupancy_to_image(np.zeros((2, 2), np.int8), "raw", negate=True)
    with pytest.raises(InputError, match="data"):
        occupancy_to_image(np.zeros((2, 2)), "raw")


# ----------------------------------------------------------------------------- errors


def _write_map(tmp_path: Path, text: str, image: bool = True) -> Path:
    if image:
        (tmp_path / "m.pgm").write_bytes(b"P5\n2 2\n255\n" + bytes([0, 205, 254, 254]))
    path = tmp_path / "m.yaml"
    path.write_text(text)
    return path


GOOD = {
    "image": "m.pgm",
    "resolution": 0.05,
    "origin": [0.0, 0.0, 0.0],
    "negate": 0,
    "occupied_thresh": 0.65,
    "free_thresh": 0.196,
}


def test_good_minimal_yaml_loads(tmp_path: Path) -> None:
    """Does a yaml without the optional mode key load in trinary mode?"""
    grid, meta = load_map_with_metadata(_write_map(tmp_path, yaml.safe_dump(GOOD)))
    assert meta.mode == "trinary"
    assert_array_equal(grid.data, [[0, 0], [100, -1]])


@pytest.mark.parametrize("key", list(GOOD))
def test_missing_key_is_named(tmp_path: Path, key: str) -> None:
    """Is a MapFormatError naming the file and the key raised when a key is missing?"""
    doc = {k: v for k, v in GOOD.items() if k != key}
    path = _write_map(tmp_path, yaml.safe_dump(doc))
    with pytest.raises(MapFormatError, match=rf"m\.yaml.*'{key}'"):
        load_map(path)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("resolution", 0.0),
        ("resolution", -0.05),
        ("resolution", "fine"),
        ("resolution", True),
        ("origin", [0.0, 0.0]),
        ("origin", ["a", 0.0, 0.0]),
        ("origin", 3.0),
        ("negate", "yes"),
        ("negate", 0.5),
        ("mode", "binary"),
        ("image", ""),
        ("image", 5),
        ("occupied_thresh", "high"),
        ("free_thresh", float("nan")),
    ],
)
def test_bad_value_is_named(tmp_path: Path, key: str, value: object) -> None:
    """Is a MapFormatError naming the file and the key raised for a wrong value?"""
    path = _write_map(tmp_path, yaml.safe_dump({**GOOD, key: value}))
    with pytest.raises(MapFormatError, match=rf"m\.yaml.*'{key}'"):
        load_map(path)


def test_inconsistent_thresholds_are_refused(tmp_path: Path) -> None:
    """Is a MapFormatError raised when free_thresh exceeds occupied_thresh?"""
    path = _write_map(tmp_path, yaml.safe_dump({**GOOD, "free_thresh": 0.8}))
    with pytest.raises(MapFormatError, match="free_thresh"):
        read_map_yaml(path)


@pytest.mark.parametrize("text", ["image: [unclosed\n", "- just\n- a list\n", "", "\tbad: tab\n"])
def test_malformed_yaml(tmp_path: Path, text: str) -> None:
    """Is a MapFormatError naming the file raised for YAML that is broken or not a mapping?"""
    with pytest.raises(MapFormatError, match=r"m\.yaml"):
        load_map(_write_map(tmp_path, text))


def test_missing_yaml_file(tmp_path: Path) -> None:
    """Is a MapFormatError naming the file raised when the yaml does not exist?"""
    with pytest.raises(MapFormatError, match=r"nothere\.yaml.*not found"):
        load_map(tmp_path / "nothere.yaml")


def test_missing_image(tmp_path: Path) -> None:
    """Is a MapFormatError naming the image and the yaml raised when the image is missing?"""
    path = _write_map(tmp_path, yaml.safe_dump(GOOD), image=False)
    with pytest.raises(MapFormatError, match=r"m\.pgm.*'image'.*m\.yaml.*not found"):
        load_map(path)


def test_unreadable_image(tmp_path: Path) -> None:
    """Is a MapFormatError naming the image raised when it is not an image at all?"""
    path = _write_map(tmp_path, yaml.safe_dump(GOOD), image=False)
    (tmp_path / "m.pgm").write_bytes(b"this is not a picture")
    with pytest.raises(MapFormatError, match=r"m\.pgm.*cannot be read"):
        load_map(path)


def test_save_refuses_what_map_server_would_misread(tmp_path: Path) -> None:
    """Is saving refused when map_server would read the map back differently?"""
    grid = OccupancyGrid(np.array([[-1, 0, 100]], np.int8), 0.05)
    with pytest.raises(InputError, match="differently"):
        save_map(grid, tmp_path / "m.yaml", free_thresh=0.25)  # grey 205 would read as free
    assert not (tmp_path / "m.yaml").exists()
    with pytest.raises(InputError, match="png"):
        save_map(grid, tmp_path / "m.yaml", mode="scale", image_name="m.pgm")
    with pytest.raises(InputError, match="bare file name"):
        save_map(grid, tmp_path / "m.yaml", image_name="sub/m.pgm")
    with pytest.raises(InputError, match="mode"):
        save_map(grid, tmp_path / "m.yaml", mode="binary")
    with pytest.raises(InputError, match="OccupancyGrid"):
        save_map(grid.data, tmp_path / "m.yaml")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("image: a.pgm\nresolution: 0.05\norigin: [0, 0, 0\nnegate: 0\n", "line 4, column 7"),
        ("image: a.pgm\n  resolution: 0.05\n", "line 2, column 13"),
        ('image: "a.pgm\n', "line 2, column 1"),
    ],
)
def test_malformed_yaml_is_one_line_naming_file_and_position(
    tmp_path: Path, text: str, where: str
) -> None:
    """Is YAML that does not parse reported on one line: the file, line and column, and the
    parser's problem (not PyYAML's four-line message with the quoted line and caret)?"""
    path = tmp_path / "maps" / "x.yaml"
    path.parent.mkdir()
    path.write_text(text, encoding="utf-8")
    with pytest.raises(MapFormatError) as info:
        labkit.io.maps.read_map_yaml(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {where}: ")
    assert "^" not in message
