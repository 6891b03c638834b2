"""The asl-hand figures shared by scripts/detect-eval and scripts/bench.

The reference (../shared/data/asl-hand/asl_hand.full.json: MediaPipe Hands'
full model on each frame, 325 x 21 x [x, y, z]) as keypoints-only truth lines,
and what docs/detection.md reports of a run against it: lost frames, the 2D
median and p95 over keypoints and frames, the worst frame's mean, frames
whose mean is within the upstream 26 px, and the jitter where the reference
is still; and in 3D against MediaPipe's world landmarks
(../shared/data/asl-hand/asl_hand_3d.full.json: metres, hand-centred, the
camera's axes): the palm's orientation and the hand's centred shape (world_row).
"""
import json
import math
import os

NAMES = ["wrist", "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
         "index_finger_mcp", "index_finger_pip", "index_finger_dip", "index_finger_tip",
         "middle_finger_mcp", "middle_finger_pip", "middle_finger_dip", "middle_finger_tip",
         "ring_finger_mcp", "ring_finger_pip", "ring_finger_dip", "ring_finger_tip",
         "pinky_mcp", "pinky_pip", "pinky_dip", "pinky_tip"]


def reference_lines(ref_path, fps=25.0):
    """The reference as truth lines ({frame, t, keypoints2d})."""
    with open(ref_path) as f:
        ref = json.load(f)
    return [{"frame": i, "t": i / fps, "keypoints2d": {n: k[:2] for n, k in zip(NAMES, fr)}}
            for i, fr in enumerate(ref)]


def write_reference(ref_path, out_path, first_only=False):
    lines = reference_lines(ref_path)
    with open(out_path, "w") as g:
        for r in lines[:1] if first_only else lines:
            g.write(json.dumps(r) + "\n")


def lines(path):
    """A JSON-lines file's records; [] when it does not exist."""
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return [json.loads(l) for l in f if l.strip()]


def errors(truth, track):
    """Per track line: the 2D distances to the truth's keypoints, or None when lost / not in the truth."""
    t = {r["frame"]: r for r in truth}
    per_frame = []
    for r in track:
        if r.get("lost") or r["frame"] not in t:
            per_frame.append(None)
            continue
        tk = t[r["frame"]]["keypoints2d"]
        e = [((r["keypoints2d"][n][0] - v[0]) ** 2 + (r["keypoints2d"][n][1] - v[1]) ** 2) ** 0.5
             for n, v in tk.items() if n in r["keypoints2d"]]
        per_frame.append(e)
    return per_frame


def pct(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, int(q * len(v)))] if v else float("nan")


def still_jitter(truth, track):
    """Mean |k(f+1) - 2k(f) + k(f-1)| of the track over the keypoints and frames where the
    reference moves under 2 px to and from its neighbours."""
    t = {r["frame"]: r for r in truth}
    k = {r["frame"]: r for r in track}
    acc = []
    for f in t:
        if any(x not in t or x not in k or k[x].get("lost") for x in (f - 1, f, f + 1)):
            continue
        for n, v in t[f]["keypoints2d"].items():
            a, c = t[f - 1]["keypoints2d"][n], t[f + 1]["keypoints2d"][n]
            if ((v[0] - a[0]) ** 2 + (v[1] - a[1]) ** 2) ** 0.5 >= 2 or \
                    ((c[0] - v[0]) ** 2 + (c[1] - v[1]) ** 2) ** 0.5 >= 2:
                continue
            if any(n not in k[x]["keypoints2d"] for x in (f - 1, f, f + 1)):
                continue
            p, q, r = (k[x]["keypoints2d"][n] for x in (f - 1, f, f + 1))
            acc.append(((r[0] - 2 * q[0] + p[0]) ** 2 + (r[1] - 2 * q[1] + p[1]) ** 2) ** 0.5)
    return sum(acc) / len(acc) if acc else float("nan")


def track_row(truth, track):
    """The figures of one run against the truth (docs/detection.md's columns)."""
    pf = errors(truth, track)
    allv = [x for e in pf if e for x in e]
    means = [sum(e) / len(e) if e else float("inf") for e in pf]
    return {"frames": len(track), "lost": sum(1 for r in track if r.get("lost")),
            "median_px": pct(allv, 0.5), "p95_px": pct(allv, 0.95),
            "worst_frame_mean_px": max(means) if means else float("nan"),
            "frames_within_26px": sum(1 for m in means if m <= 26),
            "still_jitter": still_jitter(truth, track)}


def world_reference(path):
    """MediaPipe's world landmarks per frame: {frame: [[x, y, z] mm] * 21} (the file is in metres)."""
    with open(path) as f:
        ref = json.load(f)
    return {i: [[1000.0 * c for c in k[:3]] for k in fr] for i, fr in enumerate(ref)}


def _sub(a, b):
    return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _norm(a):
    return sum(x * x for x in a) ** 0.5


def palm_normal(pts):
    """The unit normal of the plane through the wrist, index MCP and pinky MCP (21-point order)."""
    n = _cross(_sub(pts[5], pts[0]), _sub(pts[17], pts[0]))
    length = _norm(n)
    return [x / length for x in n] if length > 0 else None


def world_row(world, track):
    """A run's 3D figures against the world landmarks: the angle between the palm's normals
    (median and 90th percentile over frames, degrees; either side of the palm: the plane's
    tilt), and the mean distance of the 21 keypoints after each set is centred on its own
    mean (median over frames, mm: shape, orientation and size, not the position). Frames
    lost or without keypoints3d are left out; None when no frame has them."""
    angles, centred = [], []
    for r in track:
        k = r.get("keypoints3d")
        if r.get("lost") or not k or r["frame"] not in world or any(n not in k for n in NAMES):
            continue
        p = [k[n] for n in NAMES]
        w = world[r["frame"]]
        a, b = palm_normal(p), palm_normal(w)
        if a is None or b is None:
            continue
        d = min(1.0, abs(sum(x * y for x, y in zip(a, b))))
        angles.append(math.degrees(math.acos(d)))
        cp = [sum(q[i] for q in p) / 21 for i in range(3)]
        cw = [sum(q[i] for q in w) / 21 for i in range(3)]
        centred.append(sum(_norm(_sub(_sub(q, cp), _sub(v, cw))) for q, v in zip(p, w)) / 21)
    if not angles:
        return None
    return {"frames_3d": len(angles), "palm_normal_median_deg": pct(angles, 0.5),
            "palm_normal_p90_deg": pct(angles, 0.9), "centred_3d_median_mm": pct(centred, 0.5)}
