// An independent CPU renderer of the hand model for ground-truth sequences.
// It shares nothing with the tracker's template compositing: from the forward
// kinematics it places 3D solids (an elliptic rounded cone per phalanx, a
// rounded slab for the palm, joints split on the bisecting plane so knuckles
// are smooth spheres), ray casts them with true per-pixel depth, shades them
// (wrapped Lambertian + ambient + a little sheen) with a procedural skin
// texture fixed in link coordinates, supersamples for anti-aliasing, lays them
// over a textured background plane and adds Gaussian sensor noise. Beside the
// image it returns the label map, the depth map and the per-link truth
// visibility of design.md (`links`, `keypoints_visible`, `visibility_order`).
//
// A HandRenderer is immutable after construction (the background albedo is
// computed once), so render() may be called from any thread, concurrently.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/camera.hpp"
#include "core/model.hpp"
#include "core/record.hpp"
#include "core/state.hpp"

namespace digiteyes {

// A directional light: both direction and strength may change per frame
// (lighting drift, lighting change).
struct Lighting {
  Eigen::Vector3d to_light_camera{-0.35, -0.55, -0.75};  // toward the light, camera frame
  double intensity = 0.8;                                // diffuse strength
  double ambient = 0.33;
};

enum class BackgroundKind {
  Table,    // a desk surface: mottled, speckled, a faint printed grid; palette from the seed
  Clutter,  // the table with skin-coloured blobs and finger-like strips on it
  Flat,     // one colour (tests)
};

// The background is a textured plane behind the hand: points p (camera frame,
// mm) with normal.dot(p) == offset_mm, the normal pointing at the camera.
struct BackgroundSpec {
  BackgroundKind kind = BackgroundKind::Table;
  Eigen::Vector3d normal_camera{0, 0, -1};
  double offset_mm = -900;                 // normal.dot(p): the plane z = 900 by default
  cv::Vec3f flat_bgr{0.35f, 0.4f, 0.45f};  // albedo for Flat, 0..1
  // Clutter: blobs are placed around this camera-frame point (the hand's region).
  Eigen::Vector3d clutter_centre_camera{0, 0, 900};
};

struct RenderSettings {
  int supersample = 2;           // N x N colour samples per pixel (anti-aliasing)
  double noise_sigma = 2.0;      // Gaussian sensor noise, 8-bit levels; 0 = none
  bool texture = true;           // procedural skin texture (off: plain skin colour)
  double forearm_length_mm = 0;  // a forearm stub from the wrist (not a link); 0 = none
  // Tests: a flat albedo (BGR, 0..1) per link instead of skin; empty = skin.
  std::vector<cv::Vec3f> flat_link_bgr;
  // Render only the links marked true (empty = all, with the forearm): "the link
  // rendered alone" (the forearm is left out of masked renders).
  std::vector<bool> link_mask;
  // A keypoint is visible when, at its pixel, the nearest surface lies behind it
  // (within this), or belongs to its link or to the neighbour sharing that
  // joint, or lies within this of its own link's surface there.
  double keypoint_depth_tolerance_mm = 2.0;
  // occluded_by lists the links that hide more than this fraction of the link.
  double occluder_min_fraction = 0.01;
  uint64_t seed = 1;  // background texture and sensor noise
  BackgroundSpec background;
  cv::Vec3f skin_bgr{0.56f, 0.67f, 0.86f};  // base skin albedo (BGR, 0..1): light, unsaturated
};

// What the renderer knows about one frame besides the image.
struct RenderResult {
  cv::Mat image;   // CV_8UC3, BGR
  cv::Mat labels;  // CV_32SC1: index of the link nearest at the pixel centre, -1 none
  cv::Mat depth;   // CV_32FC1: z (mm) of that surface in the camera frame; 0 where no link
  // Per link, counted at pixel centres over the image:
  std::vector<int> covered_px;  // pixels the link's solid covers when rendered alone
  std::vector<int> visible_px;  // pixels where the link is the nearest surface
  // occluder_px[j][k]: pixels of link j's solid where link k is the nearest surface.
  std::vector<std::vector<int>> occluder_px;
  std::vector<LinkVisibility> links;          // per link, model order
  std::vector<std::string> visibility_order;  // link names, front to back
  std::vector<bool> keypoints_visible;        // model.keypointNames() order
  double ms = 0;                              // wall time of render()
};

// The nearest surface along one ray.
struct RayHit {
  int link = -1;        // -1: no link (background or forearm)
  double depth_mm = 0;  // z of the hit in the camera frame; 0 if none
  bool any = false;     // something (a link or the forearm) was hit
};

namespace detail {
struct RendererData;  // derived once per renderer: skin looks, palm slab, background, ray tables
}

class HandRenderer {
 public:
  HandRenderer(const HandModel& model, const Camera& camera, const RenderSettings& settings);

  // Renders the hand at `state`. `blur_states` (optional) are sub-frame poses whose
  // images are averaged for motion blur; labels, depth and truth are those of
  // `state`. `frame_seed` seeds this frame's sensor noise.
  RenderResult render(const HandState& state, const Lighting& light, uint64_t frame_seed,
                      const std::vector<HandState>& blur_states = {}) const;

  // Nearest surface through pixel position `px` (pixel centres at integers).
  RayHit castRay(const HandState& state, const Eigen::Vector2d& px) const;

  const HandModel& model() const { return model_; }
  const Camera& camera() const { return camera_; }
  const RenderSettings& settings() const { return settings_; }
  // Background albedo (CV_32FC3, BGR 0..1), before lighting.
  const cv::Mat& backgroundAlbedo() const;

 private:
  HandModel model_;
  Camera camera_;
  RenderSettings settings_;
  std::shared_ptr<const detail::RendererData> data_;
};

// Fills the truth fields of a FrameRecord from a render: state, keypoints2d,
// keypoints3d, links, keypoints_visible, visibility_order; lost = false.
void fillTruthRecord(const HandModel& model, const Camera& camera, const HandState& state,
                     const RenderResult& r, FrameRecord& rec);

}  // namespace digiteyes
