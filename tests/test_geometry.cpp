// core/geometry against the slow, obvious versions: hulls against the
// brute-force definition (every point on the inner side of every hull edge,
// every hull vertex an input point), areas and intersections against
// pixel counting, separating axes against sampled points, plane clipping
// against the field's sign.
#include <functional>
#include <random>

#include <gtest/gtest.h>

#include "core/geometry.hpp"

namespace digiteyes::geom {
namespace {

std::vector<Vec2> randomPoints(std::mt19937& rng, int n, double scale = 10) {
  std::uniform_real_distribution<double> u(-scale, scale);
  std::vector<Vec2> p;
  for (int i = 0; i < n; ++i) p.emplace_back(u(rng), u(rng));
  return p;
}

// Is q inside the convex CCW polygon, by the definition (left of every edge)?
bool insideSlow(const std::vector<Vec2>& poly, const Vec2& q) {
  for (size_t i = 0; i < poly.size(); ++i) {
    const Vec2 &a = poly[i], &b = poly[(i + 1) % poly.size()];
    if ((b - a).x() * (q - a).y() - (b - a).y() * (q - a).x() < -1e-9) return false;
  }
  return true;
}

// Area by counting the centres of a fine grid's cells inside the polygon(s).
double countedArea(const std::function<bool(const Vec2&)>& inside, double lo, double hi, int n) {
  const double h = (hi - lo) / n;
  int count = 0;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) count += inside(Vec2(lo + (i + 0.5) * h, lo + (j + 0.5) * h));
  return count * h * h;
}

TEST(Geometry, ConvexHullIsTheBruteForceHull) {
  std::mt19937 rng(3);
  for (int trial = 0; trial < 50; ++trial) {
    const auto p = randomPoints(rng, 3 + trial % 40);
    const auto h = convexHull(p);
    ASSERT_GE(h.size(), 3u);
    EXPECT_GT(polygonArea(h), 0) << "counter-clockwise";
    for (const auto& q : p) EXPECT_TRUE(insideSlow(h, q)) << "trial " << trial;
    for (const auto& v : h) {
      bool is_input = false;
      for (const auto& q : p) is_input = is_input || (q - v).norm() < 1e-12;
      EXPECT_TRUE(is_input);
    }
    // No vertex is redundant: without it the hull of the other points is smaller.
    for (size_t i = 0; i < h.size(); ++i) {
      std::vector<Vec2> others;
      for (const auto& q : p)
        if ((q - h[i]).norm() > 1e-12) others.push_back(q);
      EXPECT_LT(polygonArea(convexHull(others)), polygonArea(h) - 1e-12) << "vertex " << i << ", trial " << trial;
    }
  }
}

TEST(Geometry, PointInConvexAgreesWithTheDefinition) {
  std::mt19937 rng(5);
  for (int trial = 0; trial < 20; ++trial) {
    auto h = convexHull(randomPoints(rng, 12));
    if (trial % 2) std::reverse(h.begin(), h.end());  // either orientation
    auto ccw = h;
    if (polygonArea(ccw) < 0) std::reverse(ccw.begin(), ccw.end());
    for (const auto& q : randomPoints(rng, 200, 12)) EXPECT_EQ(pointInConvex(h, q), insideSlow(ccw, q));
  }
  EXPECT_FALSE(pointInConvex({Vec2(0, 0), Vec2(1, 0)}, Vec2(0.5, 0)));
}

TEST(Geometry, SegmentsIntersectAgreesWithSolvingForTheCrossing) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 2000; ++trial) {
    const auto p = randomPoints(rng, 4);
    const Vec2 d1 = p[1] - p[0], d2 = p[3] - p[2], r = p[2] - p[0];
    const double den = d1.x() * d2.y() - d1.y() * d2.x();
    if (std::abs(den) < 1e-9) continue;
    const double s = (r.x() * d2.y() - r.y() * d2.x()) / den, t = (r.x() * d1.y() - r.y() * d1.x()) / den;
    if (std::min({s, 1 - s, t, 1 - t}) > -1e-9 && std::min({s, 1 - s, t, 1 - t}) < 1e-9) continue;  // touching
    EXPECT_EQ(segmentsIntersect(p[0], p[1], p[2], p[3]), s > 0 && s < 1 && t > 0 && t < 1) << trial;
  }
}

TEST(Geometry, AreasAgreeWithCountedPixels) {
  std::mt19937 rng(11);
  for (int trial = 0; trial < 10; ++trial) {
    const auto a = convexHull(randomPoints(rng, 8));
    const auto b = convexHull(randomPoints(rng, 8));
    const double area_a = countedArea([&](const Vec2& q) { return insideSlow(a, q); }, -10, 10, 400);
    EXPECT_NEAR(polygonArea(a), area_a, 0.01 * area_a + 0.5);
    const double both =
        countedArea([&](const Vec2& q) { return insideSlow(a, q) && insideSlow(b, q); }, -10, 10, 400);
    auto b_cw = b;
    std::reverse(b_cw.begin(), b_cw.end());  // any orientation
    EXPECT_NEAR(convexIntersectionArea(a, b_cw), both, 0.02 * both + 0.5) << trial;
  }
  // Disjoint and nested.
  const std::vector<Vec2> sq = {Vec2(0, 0), Vec2(1, 0), Vec2(1, 1), Vec2(0, 1)};
  std::vector<Vec2> far = sq, small;
  for (auto& v : far) v += Vec2(5, 0);
  for (const auto& v : sq) small.push_back(0.5 * v + Vec2(0.25, 0.25));
  EXPECT_DOUBLE_EQ(convexIntersectionArea(sq, far), 0);
  EXPECT_NEAR(convexIntersectionArea(sq, small), 0.25, 1e-12);
}

TEST(Geometry, SeparatingAxesNeverMissAnOverlapOfSampledPoints) {
  std::mt19937 rng(13);
  int separated = 0;
  for (int trial = 0; trial < 300; ++trial) {
    auto a = convexHull(randomPoints(rng, 6, 4));
    auto b = convexHull(randomPoints(rng, 6, 4));
    for (auto& v : b) v += Vec2(trial % 10 - 5.0, 0);
    SatPoly A, B;
    A.build(a);
    B.build(b);
    const bool overlap = satOverlap(a, A, b, &B, 0);
    EXPECT_EQ(overlap, satOverlap(a, A, b, nullptr, 0)) << "prepared and unprepared second polygon";
    // A point inside both means they overlap: the test may be conservative, never wrong that way.
    bool common = false;
    for (const auto& q : randomPoints(rng, 400, 10)) common = common || (insideSlow(a, q) && insideSlow(b, q));
    if (common) {
      EXPECT_TRUE(overlap) << trial;
    }
    // Separated: the exact intersection area is 0.
    if (!overlap) {
      ++separated;
      EXPECT_EQ(convexIntersectionArea(a, b), 0) << trial;
    }
  }
  EXPECT_GT(separated, 10);
}

TEST(Geometry, ClipByFieldKeepsThePositiveSide) {
  // A square in the z = 1 plane cut by the field f = x - 0.3.
  const std::vector<Vec3> sq = {Vec3(0, 0, 1), Vec3(1, 0, 1), Vec3(1, 1, 1), Vec3(0, 1, 1)};
  std::vector<double> f;
  for (const auto& v : sq) f.push_back(v.x() - 0.3);
  std::vector<Vec3> out;
  clipByField(sq, f, 0, out);
  std::vector<Vec2> img;
  projectPinhole(out, img);
  for (const auto& v : out) EXPECT_GE(v.x(), 0.3 - 1e-12);
  EXPECT_NEAR(std::abs(polygonArea(img)), 0.7, 1e-12);
  clipByField(sq, std::vector<double>(4, -1), 0, out);
  EXPECT_TRUE(out.empty());
}

TEST(Geometry, OuterSimplifyContainsTheHullWithinItsBox) {
  std::mt19937 rng(17);
  int reached = 0;
  for (int trial = 0; trial < 30; ++trial) {
    const auto h = convexHull(randomPoints(rng, 30));
    const std::vector<Vec2> protect = {h[0]};
    const auto s = outerSimplify(h, 6, protect);
    EXPECT_LE(s.size(), h.size());
    reached += s.size() <= 6;
    for (const auto& q : h) EXPECT_TRUE(insideSlow(s, q)) << trial;
    Box bb, sb;
    for (const auto& q : h) bb.add(q);
    for (const auto& q : s) sb.add(q);
    EXPECT_GE(sb.x0, bb.x0 - 1e-9);
    EXPECT_LE(sb.x1, bb.x1 + 1e-9);
    bool kept = false;
    for (const auto& q : s) kept = kept || (q - h[0]).norm() < 1e-9;
    EXPECT_TRUE(kept) << "the protected point stays a vertex";
    EXPECT_GE(polygonArea(s), polygonArea(h) - 1e-9);
  }
  // The target is reached unless no cut keeps the box and the protected point.
  EXPECT_GE(reached, 5);
}

}  // namespace
}  // namespace digiteyes::geom
