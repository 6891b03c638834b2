#include "core/synth/scenarios.hpp"

#include <cmath>
#include <filesystem>
#include <functional>
#include <map>
#include <random>

#include "core/error.hpp"
#include "core/kinematics.hpp"

namespace digiteyes {

namespace {

constexpr double kDeg = M_PI / 180.0;

// 0 before a, 1 after b, a cosine ease in between.
double ease(double x, double a, double b) {
  if (x <= a) return 0;
  if (x >= b) return 1;
  return 0.5 * (1 - std::cos(M_PI * (x - a) / (b - a)));
}
// 0 outside [a, b], rising to 1 at the middle and back, smoothly.
double bump(double x, double a, double b) {
  if (x <= a || x >= b) return 0;
  return 0.5 * (1 - std::cos(2 * M_PI * (x - a) / (b - a)));
}
// 0 at x = 0 to 1 at x = T: constant speed with cosine speed ramps of length r at
// both ends (so the fingertip moves at an almost constant rate).
double progress(double x, double T, double r) {
  x = std::clamp(x, 0.0, T);
  auto head = [&](double u) { return 0.5 * (u - r / M_PI * std::sin(M_PI * u / r)); };
  const double total = T - r;
  if (x < r) return head(x) / total;
  if (x > T - r) return 1 - head(T - x) / total;
  return (r / 2 + (x - r)) / total;
}

Eigen::Matrix3d rotX(double deg) {
  return Eigen::AngleAxisd(deg * kDeg, Eigen::Vector3d::UnitX()).toRotationMatrix();
}
Eigen::Matrix3d rotY(double deg) {
  return Eigen::AngleAxisd(deg * kDeg, Eigen::Vector3d::UnitY()).toRotationMatrix();
}
Eigen::Matrix3d rotZ(double deg) {
  return Eigen::AngleAxisd(deg * kDeg, Eigen::Vector3d::UnitZ()).toRotationMatrix();
}

// Puts the palm point p_palm (palm frame, mm) at c_camera with orientation R:
// rotations then turn the hand about that point rather than about the wrist.
void placePalm(HandState& s, const Eigen::Matrix3d& camera_R_palm, const Eigen::Vector3d& p_palm,
               const Eigen::Vector3d& c_camera) {
  s.camera_R_palm = Eigen::Quaterniond(camera_R_palm).normalized();
  s.camera_t_palm_mm = c_camera - camera_R_palm * p_palm;
}

void setJoint(const HandModel& m, HandState& s, const std::string& name, double rad) {
  const int j = m.jointIndex(name);
  if (j < 0)
    throw InputError(m.source + ": scenario needs the joint '" + name + "', which the model lacks");
  s.joints_rad[j] = std::clamp(rad, m.joints[j].min_rad, m.joints[j].max_rad);
}

struct Def {
  ScenarioInfo info;
  std::function<HandState(const HandModel&, double)> pose;  // frame (fractional) -> state
  std::function<Lighting(double)> light;
  std::function<BackgroundSpec(const HandModel&, const HandState& first)> background;
  double hfov_deg = 60;    // horizontal field of view at 640x480
  double blur_frames = 0;  // > 0: exposure spans this many frames (motion blur)
  int blur_samples = 3;
};

Lighting steadyLight() {
  Lighting l;
  l.to_light_camera = Eigen::Vector3d(-0.35, -0.55, -0.75);
  l.intensity = 0.8;
  l.ambient = 0.33;
  return l;
}

// --- seed-curl (method.md §7) ----------------------------------------------
constexpr int kCurlFrames = 80;

HandState seedCurlPose(const HandModel& m, double x) {
  HandState s = HandState::rest(m);
  // The hand lies palm up on a table seen at 45 degrees, turned in the table
  // plane so that the index finger, curling up towards the camera, passes in
  // front of the middle finger.
  placePalm(s, rotX(135) * rotZ(-30), Eigen::Vector3d(0, 50, 0), Eigen::Vector3d(-25, 15, 420));
  const double p = progress(x, kCurlFrames - 1, 14);
  setJoint(m, s, "index_mcp", 72 * kDeg * p);
  setJoint(m, s, "index_pip", 98 * kDeg * p);
  setJoint(m, s, "index_dip", 62 * kDeg * p);
  return s;
}

BackgroundSpec tableUnderPalm(const HandState& first, const Eigen::Matrix3d& camera_R_table,
                              double below_mm, BackgroundKind kind) {
  BackgroundSpec bg;
  bg.kind = kind;
  bg.normal_camera = camera_R_table * Eigen::Vector3d(0, 0, 1);  // toward the camera
  const Eigen::Vector3d centre =
      first.camera_t_palm_mm + first.camera_R_palm * Eigen::Vector3d(0, 50, 0);
  bg.offset_mm = bg.normal_camera.dot(centre - below_mm * bg.normal_camera);
  bg.clutter_centre_camera = centre;
  return bg;
}

// --- full-hand --------------------------------------------------------------
constexpr int kFullFrames = 240;

HandState fullHandPose(const HandModel& m, double x) {
  HandState s = HandState::rest(m);
  const double T = kFullFrames;
  const double w = 2 * M_PI * x / T;
  // Palm facing the camera, fingers up; turns +-40 degrees about the vertical,
  // nods a little and wanders in all three directions.
  const double yaw = -40 * std::sin(w);
  const double pitch = 12 * std::sin(2 * w + 0.5);
  const double roll = 8 * std::sin(w + 1.0);
  placePalm(s, rotY(yaw) * rotX(180 + pitch) * rotZ(roll), Eigen::Vector3d(0, 55, 0),
            Eigen::Vector3d(25 * std::sin(1.5 * w), 30 + 15 * std::sin(w + 2.0),
                            470 + 40 * std::sin(2 * w)));
  // Events in sequence time u = 0..1: the fingers flex in turn; the fingers
  // spread and close; the thumb crosses in front of the palm and the fingers
  // close over it (the visibility order changes), and everything opens again.
  const double u = x / T;
  const char* fingers[] = {"index", "middle", "ring", "pinky"};
  const double grip = bump(u, 0.71, 0.97);
  for (int f = 0; f < 4; ++f) {
    const double k = bump(u, 0.02 + 0.13 * f, 0.34 + 0.13 * f);
    const std::string n = fingers[f];
    setJoint(m, s, n + "_mcp", 65 * kDeg * k + 55 * kDeg * grip);
    setJoint(m, s, n + "_pip", 85 * kDeg * k + 70 * kDeg * grip);
    setJoint(m, s, n + "_dip", 50 * kDeg * k + 35 * kDeg * grip);
  }
  const double th = bump(u, 0.61, 0.99);
  setJoint(m, s, "thumb_cmc_abd", 30 * kDeg * th);
  setJoint(m, s, "thumb_cmc_flex", 50 * kDeg * th);
  setJoint(m, s, "thumb_mcp", 45 * kDeg * th);
  setJoint(m, s, "thumb_ip", 35 * kDeg * th);
  const double spread = bump(u, 0.23, 0.61);
  setJoint(m, s, "index_abd", -8 * kDeg * spread);
  setJoint(m, s, "ring_abd", 6 * kDeg * spread);
  setJoint(m, s, "pinky_abd", 10 * kDeg * spread);
  return s;
}

Lighting clutterLight(double x) {
  // A lighting change (a lamp dims and moves) between frames 90 and 140, and a
  // slow drift all along.
  Lighting l = steadyLight();
  const double c = ease(x, 90, 140);
  const double drift = std::sin(2 * M_PI * x / 110);
  l.intensity = 0.85 - 0.35 * c + 0.04 * drift;
  l.ambient = 0.33 - 0.06 * c;
  l.to_light_camera = Eigen::Vector3d(-0.35 + 0.8 * c, -0.55 + 0.1 * drift, -0.75);
  return l;
}

// --- stop-gesture -----------------------------------------------------------
constexpr int kStopFrames = 160;

HandState stopPose(const HandModel& m, double x) {
  HandState s = HandState::rest(m);
  // Flat hand, fingers together, palm to the camera; turns about the vertical
  // axis to 75 degrees each way, near edge-on, where the fingers line up in depth.
  const double yaw = 75 * std::sin(2 * M_PI * x / kStopFrames);
  placePalm(s, rotY(yaw) * rotX(180), Eigen::Vector3d(0, 55, 0), Eigen::Vector3d(0, 25, 480));
  setJoint(m, s, "index_abd", 7 * kDeg);
  setJoint(m, s, "ring_abd", -7 * kDeg);
  setJoint(m, s, "pinky_abd", -16 * kDeg);
  setJoint(m, s, "thumb_cmc_abd", 30 * kDeg);  // the thumb alongside the index
  setJoint(m, s, "thumb_cmc_flex", -20 * kDeg);
  setJoint(m, s, "thumb_mcp_abd", 15 * kDeg);
  setJoint(m, s, "thumb_mcp", 10 * kDeg);
  return s;
}

const std::vector<Def>& defs() {
  static const std::vector<Def> d = [] {
    std::vector<Def> v;
    {
      Def s;
      s.info = {"seed-curl",
                "the report's experiment (its Sec. 6): 9-DOF model, index curls into the palm in "
                "front of the "
                "still middle finger; 45-degree table view; fingertip ~3 px/frame",
                "models/two-finger.yaml", kCurlFrames, 15.0};
      s.pose = seedCurlPose;
      s.hfov_deg = 40;
      s.light = [](double) { return steadyLight(); };
      s.background = [](const HandModel&, const HandState& first) {
        return tableUnderPalm(first, rotX(135), 15, BackgroundKind::Table);
      };
      v.push_back(s);
    }
    auto wall = [](const HandModel&, const HandState&) {
      BackgroundSpec bg;
      bg.kind = BackgroundKind::Table;
      bg.normal_camera = Eigen::Vector3d(0.12, -0.3, -1).normalized();
      bg.offset_mm = bg.normal_camera.dot(Eigen::Vector3d(0, 0, 850));
      return bg;
    };
    {
      Def s;
      s.info = {"full-hand",
                "full 27-DOF hand: palm turns +-40 degrees and translates, fingers flex in turn, "
                "the thumb "
                "crosses in front of the palm and back (the visibility order changes)",
                "models/full-hand.yaml", kFullFrames, 30.0};
      s.pose = fullHandPose;
      s.light = [](double) { return steadyLight(); };
      s.background = wall;
      v.push_back(s);
    }
    {
      Def s;
      s.info = {
          "stop-gesture",
          "flat hand, fingers together, facing the camera, turning about the vertical axis to near "
          "edge-on: the report's occlusion-ambiguity case",
          "models/full-hand.yaml", kStopFrames, 30.0};
      s.pose = stopPose;
      s.light = [](double) { return steadyLight(); };
      s.background = wall;
      v.push_back(s);
    }
    {
      Def s;
      s.info = {"fast", "full-hand at twice the speed, with motion blur (exposure of half a frame)",
                "models/full-hand.yaml", kFullFrames / 2, 30.0};
      s.pose = [](const HandModel& m, double x) { return fullHandPose(m, 2 * x); };
      s.light = [](double) { return steadyLight(); };
      s.background = wall;
      s.blur_frames = 0.5;
      v.push_back(s);
    }
    {
      Def s;
      s.info = {"clutter",
                "full-hand over skin-coloured clutter (blobs, finger-like strips), with a lighting "
                "change "
                "(frames 90-140) and slow drift",
                "models/full-hand.yaml", kFullFrames, 30.0};
      s.pose = fullHandPose;
      s.light = clutterLight;
      s.background = [](const HandModel& m, const HandState& first) {
        BackgroundSpec bg;
        bg.kind = BackgroundKind::Clutter;
        bg.normal_camera = Eigen::Vector3d(0.12, -0.3, -1).normalized();
        bg.offset_mm = bg.normal_camera.dot(Eigen::Vector3d(0, 0, 850));
        (void)m;
        bg.clutter_centre_camera =
            first.camera_t_palm_mm + first.camera_R_palm * Eigen::Vector3d(0, 60, 0);
        return bg;
      };
      v.push_back(s);
    }
    return v;
  }();
  return d;
}

const Def& findDef(const std::string& name) {
  for (const auto& d : defs())
    if (d.info.name == name) return d;
  std::string valid;
  for (const auto& d : defs()) valid += (valid.empty() ? "" : ", ") + d.info.name;
  throw InputError("unknown scenario '" + name + "' (valid: " + valid + ")");
}

}  // namespace

const std::vector<ScenarioInfo>& scenarios() {
  static const std::vector<ScenarioInfo> v = [] {
    std::vector<ScenarioInfo> out;
    for (const auto& d : defs()) out.push_back(d.info);
    return out;
  }();
  return v;
}

const ScenarioInfo& scenarioInfo(const std::string& name) { return findDef(name).info; }

HandModel personModel(const HandModel& model, uint64_t person) {
  if (person == 0) return model;
  std::mt19937_64 rng(0x9e3779b97f4a7c15ULL ^ (person * 0xbf58476d1ce4e5b9ULL));
  auto uni = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  HandModel m = model;
  const double g = uni(0.92, 1.08);
  // Per chain: bone length and width factors, drawn in the chains' order of appearance.
  std::map<std::string, std::pair<double, double>> chain;
  for (const auto& l : m.links)
    if (l.parent >= 0 && !chain.count(l.chain)) {
      const double len = uni(0.93, 1.07);
      chain[l.chain] = {len, uni(0.88, 1.12)};
    }
  std::vector<Eigen::Vector3d> scale(m.links.size());
  for (size_t i = 0; i < m.links.size(); ++i) {
    const Link& l = m.links[i];
    if (l.parent < 0) {
      scale[i] = g * Eigen::Vector3d(uni(0.95, 1.05), uni(0.95, 1.05), uni(0.9, 1.1));
    } else {
      const auto [len, wid] = chain[l.chain];
      scale[i] = g * Eigen::Vector3d(wid, len * uni(0.97, 1.03), wid);
    }
  }
  for (size_t i = 0; i < m.links.size(); ++i) {
    Link& l = m.links[i];
    const Eigen::Vector3d& k = scale[i];
    l.length_mm *= k.y();
    l.width_base_mm *= k.x();
    l.width_tip_mm *= k.x();
    l.thickness_mm *= k.z();
    for (auto& b : l.boundary) b = Eigen::Vector2d(b.x() * k.x(), b.y() * k.y());
    for (auto& kp : l.keypoints) kp.p_link = kp.p_link.cwiseProduct(k);
    if (l.parent >= 0) {
      const Link& parent = m.links[static_cast<size_t>(l.parent)];
      l.anchor_mm = l.anchor_mm.cwiseProduct(scale[static_cast<size_t>(l.parent)]);
      if (parent.parent < 0) l.anchor_mm += g * Eigen::Vector3d(uni(-3, 3), uni(-3, 3), 0);
    }
  }
  m.name = model.name + " (person " + std::to_string(person) + ")";
  return m;
}

SyntheticSequence::SyntheticSequence(const std::string& scenario, cv::Size size, uint64_t seed,
                                     const std::string& data_dir, const SynthLook& look)
    : info_(findDef(scenario).info), seed_(seed), look_(look) {
  if (size.width < 32 || size.height < 32 || size.width > 8192 || size.height > 8192)
    throw InputError("image size " + std::to_string(size.width) + "x" +
                     std::to_string(size.height) + ": expected 32..8192 pixels each way");
  const Def& d = findDef(scenario);
  model_path_ = (std::filesystem::path(data_dir) / d.info.model_file).string();
  const HandModel model = personModel(loadModel(model_path_), look.person);
  // The scenes are laid out for 640x480 with a 60-degree horizontal field of
  // view (seed-curl: 40 degrees, a longer lens); other sizes keep that focal length relative to the
  // smaller scale so the hand stays in the picture.
  Camera cam = Camera::fromFov(d.hfov_deg, 640, 480);
  const double s = std::min(size.width / 640.0, size.height / 480.0);
  cam.fx *= s;
  cam.fy *= s;
  cam.width = size.width;
  cam.height = size.height;
  cam.cx = 0.5 * size.width - 0.5;
  cam.cy = 0.5 * size.height - 0.5;
  RenderSettings st;
  st.seed = seed;
  st.forearm_length_mm = 260;
  st.texture = !look.plain_skin;
  st.background = d.background(model, d.pose(model, 0));
  renderer_ = std::make_shared<const HandRenderer>(model, cam, st);
}

ScenarioFrame SyntheticSequence::frame(int i) const {
  if (i < 0 || i >= info_.frames)
    throw InputError("scenario " + info_.name + ": frame " + std::to_string(i) +
                     " out of range 0.." + std::to_string(info_.frames - 1));
  const Def& d = findDef(info_.name);
  ScenarioFrame f;
  f.state = d.pose(model(), i);
  f.light = d.light(i);
  f.t = i / info_.fps;
  if (d.blur_frames > 0)
    for (int k = 0; k < d.blur_samples; ++k) {
      const double u =
          d.blur_samples == 1 ? 0.0 : (static_cast<double>(k) / (d.blur_samples - 1) - 0.5);
      f.blur_states.push_back(d.pose(model(), i + u * d.blur_frames));
    }
  return f;
}

RenderedFrame SyntheticSequence::render(int i) const {
  const ScenarioFrame f = frame(i);
  const RenderResult r =
      renderer_->render(f.state, f.light, static_cast<uint64_t>(i), f.blur_states);
  RenderedFrame out;
  out.image = r.image;
  out.labels = r.labels;
  out.depth = r.depth;
  out.truth.frame = i;
  out.truth.t = f.t;
  fillTruthRecord(model(), camera(), f.state, r, out.truth);
  return out;
}

}  // namespace digiteyes
