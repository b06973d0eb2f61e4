"""Hostile and unlucky input files: alias bombs, duplicate keys, huge fields, fuzzed YAML and CSV. Every one
is a clear error naming the file (exit 2), in bounded memory, and never a traceback."""

import subprocess
import sys
import textwrap

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from indoorpose._io import FileFormatError, load_yaml_file
from indoorpose.camera import Camera
from indoorpose.sitemap import SiteMap

BOMB = 'a: &a ["x","x","x","x","x","x","x","x","x"]\n' + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [" + ",".join([f"*{chr(97 + i)}"] * 9) + "]\n" for i in range(8))


def _run_measured(args, cwd):
    """Run ``indoorpose ARGS`` in a subprocess; returns (exit code, stderr, peak memory of the child in MB)."""
    code = textwrap.dedent(f"""
        import resource, subprocess, sys
        p = subprocess.run([sys.executable, "-m", "indoorpose.cli.main", *{list(args)!r}], capture_output=True,
                           text=True)
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        sys.stdout.write(str(p.returncode) + "\\n" + str(peak) + "\\n")
        sys.stdout.write(p.stderr)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, timeout=600).stdout
    rc, rss, err = out.split("\n", 2)
    return int(rc), err, int(rss) / 1024.0


def test_an_alias_bomb_map_is_refused_in_bounded_memory(tmp_path):
    assert len(BOMB) < 400
    (tmp_path / "bomb.yaml").write_text(BOMB)
    Camera(1000, 1000, 320, 240, (), 640, 480).save(tmp_path / "cam.yaml")
    import cv2
    import numpy as np

    cv2.imwrite(str(tmp_path / "img.png"), np.full((480, 640), 200, np.uint8))
    rc, err, mb = _run_measured(["locate", "img.png", "--map", "bomb.yaml", "--camera", "cam.yaml"], tmp_path)
    assert rc == 2
    assert "bomb.yaml" in err and "expands to more than 100000 values through aliases" in err
    assert len(err) < 2000 and mb < 400  # (the whole interpreter with OpenCV and NumPy is about 150-250 MB)
    with pytest.raises(FileFormatError, match="aliases"):
        load_yaml_file(tmp_path / "bomb.yaml")


def test_a_camera_file_with_a_key_twice_is_refused(tmp_path):
    path = tmp_path / "cam.yaml"
    path.write_text("fx: 1000\nfy: 1000\ncx: 320\ncy: 240\nfx: 900\n")
    with pytest.raises(FileFormatError, match=r"cam.yaml: line 5 invalid YAML: key 'fx' appears twice \(first on line "
                                              r"1\)"):
        Camera.load(path)


def test_huge_fields_are_named_errors_and_quoted_short(tmp_path):
    path = tmp_path / "site.csv"
    path.write_text("id,family,x,y,z,size,nx,ny,nz,ux,uy,uz\n1,apriltag_36h11," + "9" * 200000
                    + "x,0,0,0.1,1,0,0,0,0,1\n")
    with pytest.raises(ValueError) as info:
        SiteMap.load(path)
    assert "site.csv: line 2" in str(info.value) and "field larger than field limit" in str(info.value)
    yml = tmp_path / "site.yaml"
    yml.write_text("markers:\n  - {id: 1, family: apriltag_36h11, size: 0.1, center: '" + "z" * 200000 + "'}\n")
    with pytest.raises(ValueError) as info:
        SiteMap.load(yml)
    assert len(str(info.value)) < 400


_yaml_text = st.text(alphabet=st.sampled_from(list("ab:-[]{},&*!|>'\"#%@ \n\t0123.9eE+x")), max_size=200)


@given(_yaml_text)
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_fuzzed_yaml_gives_data_or_a_named_error(tmp_path, text):
    path = tmp_path / "f.yaml"
    path.write_text(text)
    for read in (load_yaml_file, SiteMap.load, Camera.load):
        try:
            read(path)
        except FileFormatError as exc:
            assert "f.yaml" in str(exc)
        except ValueError as exc:  # a well-formed file with bad fields (SiteMapError and Camera's field errors)
            assert str(exc)


_csv_cell = st.text(alphabet=st.sampled_from(list("0123456789.-eE+naif _,\"x")), max_size=12)


@given(st.lists(st.lists(_csv_cell, min_size=0, max_size=14), min_size=0, max_size=6))
@settings(max_examples=300, deadline=None)
def test_fuzzed_site_map_csv_gives_markers_or_a_named_error(rows):
    header = "id,family,x,y,z,size,nx,ny,nz,ux,uy,uz"
    text = "\n".join([header] + [",".join(r) for r in rows]) + "\n"
    try:
        SiteMap.from_csv_text(text, "fuzz.csv")
    except ValueError as exc:
        assert "fuzz.csv" in str(exc)


@pytest.mark.parametrize("name, text, read", [
    ("site.csv", "id,family,x,y,z,size,nx,ny,nz,ux,uy,uz,x\n", "site"),
    ("odo.csv", "x,y,phi,phi\n0,0,0,1\n", "odometry"),
    ("traj.csv", "t,x,y,z,t\n0,0,0,0,1\n", "trajectory"),
])
def test_a_csv_column_named_twice_is_refused(tmp_path, name, text, read):
    from indoorpose.readers.tours import read_odometry_csv
    from indoorpose.trajectories import read_poses

    path = tmp_path / name
    path.write_text(text)
    fn = {"site": SiteMap.load, "odometry": read_odometry_csv, "trajectory": read_poses}[read]
    with pytest.raises(FileFormatError, match=rf"{name}: line 1: column '\w+' appears twice in the header"):
        fn(path)


def _png_bomb(path, w, h):
    """A valid PNG of w x h black pixels, a few hundred kB on disk."""
    import struct
    import zlib

    comp = zlib.compressobj(9)
    row = b"\x00" * (w + 1)
    data = b"".join(comp.compress(row) for _ in range(h)) + comp.flush()

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", data) + chunk(b"IEND", b""))


def _jpeg_claiming(path, w, h):
    """A small JPEG whose frame header (SOF0) claims w x h pixels."""
    import cv2
    import numpy as np

    ok, buf = cv2.imencode(".jpg", np.full((32, 32), 128, np.uint8))
    b = bytearray(buf.tobytes())
    i = b.index(b"\xff\xc0")
    b[i + 5:i + 7] = h.to_bytes(2, "big")
    b[i + 7:i + 9] = w.to_bytes(2, "big")
    path.write_bytes(bytes(b))


@pytest.mark.parametrize("shape", [(1, 1), (2, 2), (1, 100)])
def test_tiny_images_are_skipped_with_the_reason_not_a_crash(tmp_path, shape):
    import cv2
    import numpy as np

    cv2.imwrite(str(tmp_path / "tiny.png"), np.full(shape, 128, np.uint8))
    for fam in ("apriltag_36h11", "coded24"):
        rc, err, _ = _run_measured(["detect", "tiny.png", "--family", fam], tmp_path)
        assert rc == 1 and "too small to hold a marker (at least 16 px a side)" in err
    # the detector itself, given such an array (the AprilTag library crashed the process on it)
    code = ("import numpy as np; from indoorpose.markers.detector import MarkerDetector; "
            f"img = np.full({shape}, 128, np.uint8); "
            "print(len(MarkerDetector(['apriltag_36h11', 'coded24', 'aruco_4x4_50']).detect(img)))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and p.stdout.strip() == "0"


@pytest.mark.parametrize("kind", ["png", "jpeg"])
def test_decompression_bombs_are_refused_from_the_header(tmp_path, kind):
    path = tmp_path / ("bomb.png" if kind == "png" else "bomb.jpg")
    (_png_bomb if kind == "png" else _jpeg_claiming)(path, 20000, 20000)
    assert path.stat().st_size < 500_000
    rc, err, mb = _run_measured(["detect", path.name], tmp_path)
    assert rc == 1 and "20000x20000 pixels is over the limit of 100000000 per image (--max-pixels raises it)" in err
    assert mb < 400  # decoding it would take 400 MB (grey) to 1.2 GB (colour) more
    rc, err, _ = _run_measured(["detect", path.name, "--max-pixels", "0"], tmp_path)
    assert rc == 2 and "argument --max-pixels: must be from 1 to" in err


def test_a_tiny_first_image_does_not_abort_calibrate(tmp_path, capsys):
    import cv2
    import numpy as np

    from indoorpose.cli.main import main

    assert main(["simulate", "boards", "--images", "8", "--out", str(tmp_path / "b")]) == 0
    cv2.imwrite(str(tmp_path / "b" / "000_tiny.png"), np.zeros((1, 1), np.uint8))
    assert main(["calibrate", str(tmp_path / "b"), "--grid", "9x6", "--square", "0.025", "--min-images", "6",
                 "--out", str(tmp_path / "cam.yaml")]) == 0
    out = capsys.readouterr()
    assert "000_tiny.png" in out.out + out.err and "too small to hold a marker" in out.out + out.err


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 70000), st.integers(1, 70000), st.sampled_from([0, 2, 4, 6]))
def test_a_png_header_read_here_gives_pillows_size(width, height, colour_type):
    # the IHDR read without Pillow (a one-photo command's start) against Pillow's, on headers of any size with too
    # little pixel data (neither reads it), as in a decompression bomb
    import io
    import struct
    import zlib

    import numpy as np
    from PIL import Image

    from indoorpose._io.images import _header

    ihdr = struct.pack(">IIBBBBB", width, height, 8, colour_type, 0, 0, 0)
    idat = zlib.compress(b"\x00" * 64)

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")
    limit, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None  # as the reader did: the size is all it asks for
    try:
        with Image.open(io.BytesIO(png)) as im:
            pillow = im.size
    finally:
        Image.MAX_IMAGE_PIXELS = limit
    assert _header(np.frombuffer(png, np.uint8)) == ((width, height), 1) and pillow == (width, height)
