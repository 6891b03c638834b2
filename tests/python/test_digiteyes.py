# The Python module (app/python) through its public API, run by ctest
# python_module with Debian's python3-pytest and the built module on
# PYTHONPATH: tracking a rendered sequence against its truth, the record's
# fields and types, the initial pose from a file, a dict and the detector, the
# detector on a shipped image and a rendered hand, bad input at each door, and
# README's "Use from Python" snippet as written there.
import json
import math
import os
import pathlib
import re

import numpy as np
import pytest

import digiteyes

SOURCE = pathlib.Path(os.environ.get("DIGITEYES_SOURCE_DIR", pathlib.Path(__file__).resolve().parents[2]))


@pytest.fixture(scope="module")
def full_hand():
    """The first 20 frames of the full-hand scenario with their truth (rendered once)."""
    seq = digiteyes.Sequence("full-hand")
    return seq, [seq.render(i) for i in range(20)]


def keypoint_errors(record, truth):
    return [math.dist(record["keypoints2d"][n], p) for n, p in truth["keypoints2d"].items() if n in record["keypoints2d"]]


def test_tracks_full_hand_within_bounds(full_hand):
    seq, frames = full_hand
    tracker = digiteyes.Tracker(seq.camera, init=frames[0][1]["state"])
    errors, lost = [], 0
    for image, truth in frames:
        r = tracker.track(image, t=truth["t"])
        lost += r["lost"]
        errors += keypoint_errors(r, truth)
    assert lost == 0
    assert len(errors) == 20 * 21
    # The project's bar for full-hand (README, tests/test_tracking.cpp): median under 3 px.
    assert np.median(errors) < 3.0, np.median(errors)
    assert np.percentile(errors, 95) < 30.0


def test_record_fields_and_types(full_hand):
    seq, frames = full_hand
    tracker = digiteyes.Tracker(seq.camera, init=frames[0][1]["state"])
    r = tracker.track(frames[0][0], t=0.5)
    assert r["frame"] == 0 and r["t"] == 0.5
    assert isinstance(r["lost"], bool) and isinstance(r["iterations"], int)
    for key in ("residual", "confidence", "ms"):
        assert isinstance(r[key], float), key
    assert sorted(r["state"]) == sorted(tracker.state_names)
    assert len(tracker.state_names) == 28 and all(isinstance(v, float) for v in r["state"].values())
    assert set(r["keypoints2d"]) == set(digiteyes.KEYPOINT_NAMES) == set(tracker.keypoint_names)
    assert all(len(p) == 2 for p in r["keypoints2d"].values())
    assert all(len(p) == 3 and p[2] > 0 for p in r["keypoints3d"].values())  # mm, in front of the camera
    assert all(isinstance(v, bool) for v in r["keypoints_visible"].values())
    assert set(r["visibility_order"]) == set(r["links"])
    for link in r["links"].values():
        assert 0.0 <= link["visible"] <= 1.0 and isinstance(link["occluded_by"], list)
    # The same object as the JSON line `digiteyes track --out` writes: it survives a round trip.
    assert json.loads(json.dumps(r)) == r
    assert tracker.track(frames[1][0])["frame"] == 1


def test_tracks_gray_frames(full_hand):
    seq, frames = full_hand
    # BGR to gray with OpenCV's weights (what the tracker does itself with a colour frame).
    gray = [np.ascontiguousarray(np.clip(im @ [0.114, 0.587, 0.299] + 0.5, 0, 255).astype(np.uint8)) for im, _ in frames[:5]]
    tracker = digiteyes.Tracker(seq.camera, init=frames[0][1]["state"], detector=False)
    records = [tracker.track(g) for g in gray]
    assert not any(r["lost"] for r in records)
    assert np.median(keypoint_errors(records[-1], frames[4][1])) < 3.0


def test_init_from_file_and_yaml_camera(full_hand, tmp_path):
    seq, frames = full_hand
    seq.camera.save(str(tmp_path / "camera.yaml"))
    (tmp_path / "init.json").write_text(json.dumps({"state": frames[0][1]["state"]}))
    from_file = digiteyes.Tracker(str(tmp_path / "camera.yaml"), init=str(tmp_path / "init.json"), detector=False)
    from_dict = digiteyes.Tracker(seq.camera, init=frames[0][1]["state"], detector=False)
    a, b = from_file.track(frames[0][0], t=0), from_dict.track(frames[0][0], t=0)
    assert a["state"] == pytest.approx(b["state"], abs=1e-6)
    assert a["keypoints2d"] == pytest.approx(b["keypoints2d"], abs=1e-3)


def test_fov_camera():
    cam = digiteyes.Camera.from_fov(60, 640, 480)
    t = digiteyes.Tracker(fov=60, size=(640, 480), init={"palm_tz": 400.0})
    assert (t.camera.width, t.camera.height) == (640, 480) and t.camera.fx == pytest.approx(cam.fx)


def test_starts_from_the_detector(full_hand):
    seq, frames = full_hand
    tracker = digiteyes.Tracker(seq.camera)  # init None: the hand detector
    records = [tracker.track(image) for image, _ in frames[:10]]
    assert tracker.started and not any(r["lost"] for r in records)
    # The detector's keypoints sit about 27 px from the renderer's model keypoints
    # (docs/detection.md: its bias on rendered hands); the fit started there stays.
    for r, (_, truth) in zip(records, frames):
        assert np.median(keypoint_errors(r, truth)) < 40.0


def test_evidence_only_when_the_detector_started_the_track(full_hand):
    # As `digiteyes track`'s defaults: from the detector, its keypoints are
    # evidence on every 2nd frame; after a given pose, none (it only re-acquires).
    seq, frames = full_hand
    auto = digiteyes.Tracker(seq.camera)
    given = digiteyes.Tracker(seq.camera, init=frames[0][1]["state"])
    a = [auto.track(image) for image, _ in frames[:6]]
    g = [given.track(image) for image, _ in frames[:6]]
    assert [r.get("evidence_keypoints", 0) > 0 for r in a[:5]] == [True, False, True, False, True]
    assert not any("evidence_keypoints" in r for r in g)
    never = digiteyes.Tracker(seq.camera, detect_every=0)
    assert not any("evidence_keypoints" in never.track(image) for image, _ in frames[:4])
    with pytest.raises(digiteyes.Error, match="detect_every"):
        digiteyes.Tracker(seq.camera, detect_every=-1)


def test_evidence_networks_are_their_own_choice(full_hand):
    # As `track --evidence-models`: the evidence from MediaPipe's full network
    # by default, the start from the 2020 one; "same" (or detector_models
    # given) takes the start's networks for both.
    seq, frames = full_hand
    runs = {}
    for name, kw in {"default": {}, "full": {"evidence_models": "full"}, "same": {"evidence_models": "same"},
                     "2020": {"detector_models": "2020"}}.items():
        t = digiteyes.Tracker(seq.camera, **kw)
        runs[name] = [t.track(image, t=i / 30)["keypoints2d"] for i, (image, _) in enumerate(frames[:6])]
    assert runs["default"] == runs["full"]
    assert runs["same"] == runs["2020"]
    assert runs["default"] != runs["same"]
    with pytest.raises(digiteyes.Error, match="/nonexistent/ev/palm_detection.onnx"):
        digiteyes.Tracker(seq.camera, evidence_models="/nonexistent/ev")
    with pytest.raises(digiteyes.Error, match="evidence_models: expected a name or a folder path"):
        digiteyes.Tracker(seq.camera, evidence_models=3)


def test_hand_fixes_the_side(full_hand):
    # hand= as `track --hand`: the model mirrored to that hand and kept so.
    seq, frames = full_hand
    state = frames[0][1]["state"]
    assert digiteyes.Tracker(seq.camera, init=state).side == "right"
    left = digiteyes.Tracker(seq.camera, init=state, hand="left")
    assert left.side == "left"
    r = left.track(frames[0][0], t=0)
    assert all(math.isfinite(v) for v in r["state"].values())
    right = digiteyes.Tracker(seq.camera, hand="right")  # started by the detector on a right hand
    right.track(frames[0][0], t=0)
    assert right.started and right.side == "right"
    with pytest.raises(digiteyes.Error, match="hand: expected 'left' or 'right'"):
        digiteyes.Tracker(seq.camera, hand="both")
    with pytest.raises(digiteyes.Error, match="hand"):
        digiteyes.Tracker(seq.camera, hand=1)


def test_fitter_gives_back_a_rendered_hand(full_hand):
    """digiteyes.Fitter on the truth's own 2D keypoints: its keypoints, 3D and joints come back."""
    seq, frames = full_hand
    fitter = digiteyes.Fitter(seq.camera, model=seq.model_path)
    assert fitter.hand == "right"
    for image, truth in frames[:5]:
        r = fitter.fit(truth["keypoints2d"], t=truth["t"])
        assert not r["lost"] and r["residual"] < 1.0, r.get("events")
        assert max(keypoint_errors(r, truth)) < 2.0
        assert max(math.dist(r["keypoints3d"][n], p) for n, p in truth["keypoints3d"].items()) < 10.0
        assert abs(r["state"]["index_mcp"] - truth["state"]["index_mcp"]) < 0.1
    # Too few keypoints: a lost line that says why; the next fit starts afresh.
    r = fitter.fit({"wrist": (320, 240)})
    assert r["lost"] and "too few keypoints" in r["events"][0]
    assert not fitter.fit(frames[0][1]["keypoints2d"])["lost"]
    with pytest.raises(digiteyes.Error, match="keypoints"):
        fitter.fit([1, 2, 3])
    with pytest.raises(digiteyes.Error, match="no camera"):
        digiteyes.Fitter()


def test_waits_for_a_hand():
    table = digiteyes.imread(str(SOURCE / "data/images/table.jpg"))
    tracker = digiteyes.Tracker(fov=60, size=(table.shape[1], table.shape[0]))
    r = tracker.track(table)
    assert r["lost"] and not tracker.started and not r.get("state")
    assert any(e.startswith("waiting for a hand: ") for e in r["events"])


def test_detector_on_a_shipped_image_and_a_rendered_hand(full_hand):
    det = digiteyes.HandDetector()
    table = digiteyes.imread(str(SOURCE / "data/images/table.jpg"))
    assert table.dtype == np.uint8 and table.ndim == 3 and table.shape[2] == 3
    d = det.detect(table)
    assert d["lost"] and d["presence"] < 0.5 and not d.get("keypoints2d")
    image, truth = full_hand[1][0]
    det.reset()
    d = det.detect(image)
    assert not d["lost"] and d["presence"] >= 0.5 and 0.0 <= d["handedness"] <= 1.0
    assert sorted(d["keypoints2d"]) == sorted(digiteyes.KEYPOINT_NAMES)
    assert np.median(keypoint_errors(d, truth)) < 40.0  # about 29 px: the bias above
    gray = np.ascontiguousarray(image[:, :, 1])
    assert "presence" in det.detect(gray)
    # flip=True (--detector-flip): the mirrored crop's reading averaged in.
    flipping = digiteyes.HandDetector(flip=True)
    f = flipping.detect(image)
    assert not f["lost"] and sorted(f["keypoints2d"]) == sorted(digiteyes.KEYPOINT_NAMES)
    moved = max(np.hypot(*np.subtract(f["keypoints2d"][n], d["keypoints2d"][n])) for n in digiteyes.KEYPOINT_NAMES)
    assert moved > 0.5, "flip=True did not change the reading"
    with pytest.raises(TypeError):
        digiteyes.HandDetector(None, True)  # flip is keyword-only


@pytest.mark.parametrize(
    "frame, words",
    [
        (np.zeros((480, 640, 3), np.float32), ["dtype uint8", "float32"]),
        (np.zeros((480, 640, 4), np.uint8), ["shape", "(480, 640, 4)"]),
        (np.zeros((480,), np.uint8), ["shape", "(480,)"]),
        (np.zeros((240, 320, 3), np.uint8), ["320x240", "camera is 640x480"]),
        (np.zeros((480, 640, 3), np.uint8)[::-1], ["not C-contiguous", "ascontiguousarray"]),
        (np.zeros((640, 480, 3), np.uint8).transpose(1, 0, 2), ["not C-contiguous"]),
        ([[0, 1], [2, 3]], ["numpy array", "list"]),
    ],
)
def test_bad_frames_raise_clear_errors(frame, words):
    tracker = digiteyes.Tracker(fov=60, size=(640, 480), init={"palm_tz": 400.0})
    with pytest.raises(digiteyes.Error) as e:
        tracker.track(frame)
    for w in words:
        assert w in str(e.value)
    assert not tracker.started


def test_a_contiguous_copy_of_a_refused_view_tracks(full_hand):
    seq, frames = full_hand
    image, truth = frames[0]
    fortran = np.asfortranarray(image)
    tracker = digiteyes.Tracker(seq.camera, init=truth["state"], detector=False)
    with pytest.raises(digiteyes.Error, match="not C-contiguous"):
        tracker.track(fortran)
    r = tracker.track(np.ascontiguousarray(fortran), t=0)
    same = digiteyes.Tracker(seq.camera, init=truth["state"], detector=False).track(image, t=0)
    assert r["state"] == same["state"]


def test_version():
    assert re.fullmatch(r"\d+\.\d+\.\d+", digiteyes.__version__)


def test_bad_detector_frame():
    with pytest.raises(digiteyes.Error, match="dtype uint8"):
        digiteyes.HandDetector().detect(np.zeros((64, 64, 3), np.int16))


def test_bad_arguments_carry_the_project_messages(tmp_path):
    assert issubclass(digiteyes.Error, ValueError)
    with pytest.raises(digiteyes.Error, match="no camera"):
        digiteyes.Tracker(init={"palm_tz": 400.0})
    with pytest.raises(digiteyes.Error, match="nonexistent.yaml"):
        digiteyes.Tracker("/nonexistent.yaml")
    with pytest.raises(digiteyes.Error, match=r"fov: expected degrees in \(1, 179\)"):
        digiteyes.Tracker(fov=200, size=(640, 480))
    with pytest.raises(digiteyes.Error, match="size="):
        digiteyes.Tracker(fov=60)
    with pytest.raises(digiteyes.Error, match=r"size: expected \(WIDTH, HEIGHT\) in pixels, got '640x480'"):
        digiteyes.Tracker(fov=60, size="640x480")
    with pytest.raises(digiteyes.Error, match="init: expected a dict of state name: number"):
        digiteyes.Tracker(fov=60, size=(640, 480), init={"palm_tz": "near"})
    with pytest.raises(digiteyes.Error, match="camera: expected a path"):
        digiteyes.Tracker(camera=3)
    with pytest.raises(digiteyes.Error, match="camera and fov"):
        digiteyes.Tracker("camera.yaml", fov=60)
    with pytest.raises(digiteyes.Error, match="no_such_dof"):
        digiteyes.Tracker(fov=60, size=(640, 480), init={"no_such_dof": 1.0})
    with pytest.raises(digiteyes.Error, match="missing.yaml"):
        digiteyes.Tracker(fov=60, size=(640, 480), model=str(tmp_path / "missing.yaml"))
    (tmp_path / "bad.json").write_text("{ not json")
    with pytest.raises(digiteyes.Error, match="bad.json"):
        digiteyes.Tracker(fov=60, size=(640, 480), init=str(tmp_path / "bad.json"))
    with pytest.raises(digiteyes.Error, match="detector=False"):
        digiteyes.Tracker(fov=60, size=(640, 480), detector=False)
    with pytest.raises(digiteyes.Error, match="/nonexistent/models"):
        digiteyes.HandDetector("/nonexistent/models")
    with pytest.raises(digiteyes.Error, match="unknown scenario"):
        digiteyes.Sequence("no-such-scenario")
    with pytest.raises(IndexError):
        digiteyes.Sequence("seed-curl").render(10**6)
    with pytest.raises(digiteyes.Error, match="cannot read"):
        digiteyes.imread(str(tmp_path / "none.png"))


def test_readme_snippet_runs(capsys):
    """README's "Use from Python" example, taken from README.md so that the two cannot drift."""
    readme = (SOURCE / "README.md").read_text()
    section = readme.split("## Use from Python", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert blocks, "README.md: no ```python block under ## Use from Python"
    exec(compile(blocks[0], "README.md (Use from Python)", "exec"), {})
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) >= 10 and lines[0].startswith("0 False")
