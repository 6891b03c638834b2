"""scripts/asl_metrics.py's 3D figures against MediaPipe's world landmarks (world_row):
hand-made hands with known answers: the same hand moved (0 degrees, 0 mm), turned
30 degrees about the image's x axis (30 degrees), grown 10 % (the centred error
is 10 % of the keypoints' mean distance from their centre), lost frames and lines
without keypoints3d left out, and a run with no 3D at all (None)."""
import math
import os
import sys
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts"))
import asl_metrics as am  # noqa: E402


def hand():
    """21 points (mm) of a flat hand facing the camera (z = 0 plane), wrist at the origin,
    index MCP and pinky MCP spread in x, the fingers up (-y), a little relief in z."""
    pts = [[0.0, 0.0, 0.0]]
    for i in range(4):  # thumb
        pts.append([30.0 + 10 * i, -20.0 - 15 * i, 2.0 * i])
    for f, x in enumerate((25.0, 8.0, -8.0, -25.0)):
        for j in range(4):
            pts.append([x, -90.0 - 25 * j, 1.5 * j])
    return pts


def line(frame, pts, lost=False):
    r = {"frame": frame, "lost": lost}
    if pts is not None:
        r["keypoints3d"] = {n: p for n, p in zip(am.NAMES, pts)}
    return r


def turn_x(pts, deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return [[x, c * y - s * z, s * y + c * z] for x, y, z in pts]


class WorldRow(unittest.TestCase):
    def test_known_answers(self):
        h = hand()
        world = {0: h, 1: h, 2: h, 3: h, 4: h}
        moved = [[x + 40, y - 7, z + 450] for x, y, z in h]
        r = am.world_row(world, [line(0, moved)])
        self.assertAlmostEqual(r["palm_normal_median_deg"], 0, places=6)
        self.assertAlmostEqual(r["centred_3d_median_mm"], 0, places=6)
        # Turned 30 degrees about x (the palm tilted toward the camera): its normal turns 30.
        r = am.world_row(world, [line(1, turn_x(h, 30))])
        self.assertAlmostEqual(r["palm_normal_median_deg"], 30, places=6)
        # Grown 10 % about its centre: the centred error is 0.1 x the mean distance to the centre.
        c = [sum(p[i] for p in h) / 21 for i in range(3)]
        grown = [[c[i] + 1.1 * (p[i] - c[i]) for i in range(3)] for p in h]
        spread = sum(math.dist(p, c) for p in h) / 21
        r = am.world_row(world, [line(2, grown)])
        self.assertAlmostEqual(r["centred_3d_median_mm"], 0.1 * spread, places=6)
        self.assertAlmostEqual(r["palm_normal_median_deg"], 0, places=6)
        # A lost line and one without keypoints3d are not counted.
        r = am.world_row(world, [line(3, turn_x(h, 80), lost=True), line(4, None), line(0, moved)])
        self.assertEqual(r["frames_3d"], 1)
        self.assertAlmostEqual(r["palm_normal_median_deg"], 0, places=6)
        self.assertIsNone(am.world_row(world, [line(0, None)]))

    def test_world_reference_is_in_millimetres(self):
        import json
        import tempfile
        with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
            json.dump([[[0.001 * i, 0.002, -0.003] for i in range(21)]], f)
        try:
            w = am.world_reference(f.name)
        finally:
            os.unlink(f.name)
        self.assertEqual(len(w[0]), 21)
        self.assertAlmostEqual(w[0][3][0], 3.0)
        self.assertAlmostEqual(w[0][3][2], -3.0)


if __name__ == "__main__":
    unittest.main()
