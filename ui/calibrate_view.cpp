#include "ui/calibrate_view.hpp"

#include <algorithm>
#include <cstdio>

#include "core/camera.hpp"

namespace digiteyes::ui {

namespace {

Eigen::Vector2d px(const cv::Point2f& p) { return {p.x, p.y}; }

Eigen::Vector4f rgba(const Eigen::Vector3f& c, float a) { return {c.x(), c.y(), c.z(), a}; }

cv::Vec4f hudRgba(const Eigen::Vector3f& c) { return {c.x(), c.y(), c.z(), 1}; }

void line(Scene& s, const Eigen::Vector2d& a, const Eigen::Vector2d& b, float w,
          const Eigen::Vector4f& c) {
  s.overlay.push_back({OverlayShape::Kind::kLine, a, b, w, c});
}

void disc(Scene& s, const Eigen::Vector2d& a, float r, const Eigen::Vector4f& c) {
  s.overlay.push_back({OverlayShape::Kind::kDisc, a, a, r, c});
}

std::string stateLine(const CalibrateDisplay& d) {
  const std::string board =
      std::to_string(d.pattern.width) + "x" + std::to_string(d.pattern.height);
  switch (d.state) {
    case BoardState::kNone:
      return "no " + board + " board in view";
    case BoardState::kTaken:
      return d.sequence ? "board steady: view taken" : "view taken";
    case BoardState::kMoving:
      return "board moving: hold it still";
    case BoardState::kBlurred:
      return "board blurred: hold it still (or more light)";
    case BoardState::kTooSimilar:
      return std::string(d.sequence ? "board steady, but " : "") +
             "like a view already taken: move it to an empty cell, tilt it or change the distance";
    case BoardState::kFull:
      return "enough views: c or q calibrates";
  }
  return "";
}

}  // namespace

const char* boardStateName(BoardState s) {
  switch (s) {
    case BoardState::kNone:
      return "none";
    case BoardState::kTaken:
      return "taken";
    case BoardState::kMoving:
      return "moving";
    case BoardState::kBlurred:
      return "blurred";
    case BoardState::kTooSimilar:
      return "too_similar";
    case BoardState::kFull:
      return "full";
  }
  return "?";
}

Eigen::Vector3f boardStateRgb(BoardState s) {
  switch (s) {
    case BoardState::kNone:
      return {0.6f, 0.6f, 0.6f};
    case BoardState::kTaken:
      return {0.2f, 1.0f, 0.3f};
    case BoardState::kMoving:
      return {1.0f, 0.85f, 0.1f};
    case BoardState::kBlurred:
      return {1.0f, 0.45f, 0.1f};
    case BoardState::kTooSimilar:
      return {0.25f, 0.75f, 1.0f};
    case BoardState::kFull:
      return {0.85f, 0.85f, 0.85f};
  }
  return {1, 1, 1};
}

Eigen::Vector3f coverageTintRgb() { return {0.15f, 0.85f, 0.3f}; }

void buildCalibrateScene(const CalibrateDisplay& d, Scene& scene, Hud& hud) {
  scene = Scene{};
  scene.frame = d.frame;
  const int W = std::max(d.frame.width, 1), H = std::max(d.frame.height, 1);
  // The raw frame: corners are in its pixels, so no undistortion.
  scene.camera = Camera::fromFov(60, W, H);
  scene.undistort = false;

  // Coverage: the 3 x 3 cells of ViewSelector::coverage (image x in [-0.5, W - 0.5]).
  auto edgeX = [&](int k) { return k * W / 3.0 - 0.5; };
  auto edgeY = [&](int k) { return k * H / 3.0 - 0.5; };
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) {
      const int n = d.coverage[static_cast<size_t>(r * 3 + k)];
      if (n <= 0) continue;
      const float a = std::min(kCoverageTintMaxAlpha, 0.12f + 0.003f * float(n));
      scene.overlay.push_back({OverlayShape::Kind::kRect,
                               {edgeX(k), edgeY(r)},
                               {edgeX(k + 1), edgeY(r + 1)},
                               1,
                               rgba(coverageTintRgb(), a)});
    }
  const Eigen::Vector4f grid(1, 1, 1, 0.45f);
  for (int k = 1; k < 3; ++k) {
    line(scene, {edgeX(k), -0.5}, {edgeX(k), H - 0.5}, 1, grid);
    line(scene, {-0.5, edgeY(k)}, {W - 0.5, edgeY(k)}, 1, grid);
  }
  // The views taken so far.
  const Eigen::Vector4f taken = rgba(boardStateRgb(BoardState::kTaken), 0.5f);
  for (const auto& q : d.view_outlines)
    for (int i = 0; i < 4; ++i) line(scene, px(q[i]), px(q[(i + 1) % 4]), 1, taken);

  // The board in this frame.
  const size_t cols = static_cast<size_t>(std::max(d.pattern.width, 1));
  const size_t rows = static_cast<size_t>(std::max(d.pattern.height, 1));
  if (!d.corners.empty() && d.corners.size() == cols * rows) {
    const Eigen::Vector3f c = boardStateRgb(d.state);
    const cv::Point2f q[4] = {d.corners[0], d.corners[cols - 1], d.corners[cols * rows - 1],
                              d.corners[cols * (rows - 1)]};
    for (int i = 0; i < 4; ++i) line(scene, px(q[i]), px(q[(i + 1) % 4]), 2, rgba(c, 0.9f));
    const Eigen::Vector4f ring(0, 0, 0, 0.85f), solid = rgba(c, 1);
    disc(scene, px(d.corners[0]), kCornerRingRadiusPx + 4, solid);  // the first corner
    for (const auto& p : d.corners) {
      disc(scene, px(p), kCornerRingRadiusPx, ring);
      disc(scene, px(p), kCornerMarkerRadiusPx, solid);
    }
  }
  // A view was just taken: a green border, fading.
  if (d.since_taken_s < kFlashSeconds) {
    const float a = float(0.9 * (1 - d.since_taken_s / kFlashSeconds));
    const Eigen::Vector4f f = rgba(boardStateRgb(BoardState::kTaken), a);
    const Eigen::Vector2d c0(-0.5, -0.5), c1(W - 0.5, -0.5), c2(W - 0.5, H - 0.5),
        c3(-0.5, H - 0.5);
    line(scene, c0, c1, 8, f);
    line(scene, c1, c2, 8, f);
    line(scene, c2, c3, 8, f);
    line(scene, c3, c0, 8, f);
  }

  // ---- the HUD ----
  hud = Hud{};
  int covered = 0;
  for (int n : d.coverage) covered += n > 0 ? 1 : 0;
  char buf[256];
  if (!d.status.empty()) {
    hud.top.push_back({d.status, d.status_rgba});
  } else {
    std::snprintf(buf, sizeof buf, "CALIBRATION  views %d/%d (need %d) | coverage %d/9 cells",
                  d.views, d.max_views, d.min_views, covered);
    const bool enough = d.views >= d.min_views;
    hud.top.push_back({buf, enough ? cv::Vec4f(0.5f, 1, 0.5f, 1) : cv::Vec4f(1, 0.85f, 0.3f, 1)});
  }
  if (d.status.empty())  // collecting: what the board is doing
    hud.top.push_back({stateLine(d), d.state == BoardState::kNone
                                         ? cv::Vec4f(0.8f, 0.8f, 0.8f, 1)
                                         : hudRgba(boardStateRgb(d.state))});
  if (!d.notice.empty())
    hud.top.push_back({d.notice, {1, 0.85f, 0.3f, 1}});
  else
    hud.top.push_back(
        {d.empty_cells.empty() ? "all 9 cells covered" : "empty cells: " + d.empty_cells,
         {0.8f, 0.8f, 0.8f, 1}});
  std::snprintf(buf, sizeof buf, "%s | detection %.0f ms", d.label.c_str(), d.detect_ms);
  hud.top.push_back({buf, {1, 1, 1, 1}});
  const cv::Vec4f help(0.8f, 0.8f, 0.8f, 1);
  hud.bottom.push_back(
      {"hold the board still at new places, distances and tilts; fill all 9 cells", help});
  std::snprintf(buf, sizeof buf,
                "c: calibrate now | q, Esc: finish (calibrates with %d or more views)",
                d.min_views);
  hud.bottom.push_back({buf, help});
}

}  // namespace digiteyes::ui
