#include "core/model.hpp"

#include <cmath>
#include <set>

#include "core/error.hpp"
#include "core/yaml_util.hpp"

namespace digiteyes {

namespace {

constexpr double kDeg = M_PI / 180.0;

Eigen::Matrix3d rpyDeg(const Eigen::Vector3d& rpy) {
  // Rotations about x, then y, then z of the parent frame.
  return (Eigen::AngleAxisd(rpy.z() * kDeg, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(rpy.y() * kDeg, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(rpy.x() * kDeg, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

// Default template boundary: the link's trapezoid with rounded ends, CCW in (u, v).
std::vector<Eigen::Vector2d> defaultBoundary(const Link& l) {
  std::vector<Eigen::Vector2d> b;
  const int kArc = 6;
  double rb = l.width_base_mm / 2, rt = l.width_tip_mm / 2;
  // Rounded caps of radius r/2 keep the outline inside the solid's silhouette.
  double cap_b = std::min(rb * 0.5, l.length_mm * 0.2), cap_t = std::min(rt, l.length_mm * 0.35);
  for (int i = 0; i <= kArc; ++i) {  // base cap, from +u to -u through v < cap
    double a = -M_PI / 2 * i / kArc;
    b.emplace_back(rb * std::cos(a), cap_b + cap_b * std::sin(a));
  }
  for (int i = kArc; i >= 0; --i) {
    double a = -M_PI / 2 * i / kArc;
    b.emplace_back(-rb * std::cos(a), cap_b + cap_b * std::sin(a));
  }
  b.erase(b.begin() + kArc + 1);  // duplicate at u = 0
  for (int i = 0; i <= kArc; ++i) {  // tip cap, from -u to +u
    double a = M_PI / 2 * i / kArc;
    b.emplace_back(-rt * std::cos(a), l.length_mm - cap_t + cap_t * std::sin(a));
  }
  for (int i = kArc - 1; i >= 0; --i) {
    double a = M_PI / 2 * i / kArc;
    b.emplace_back(rt * std::cos(a), l.length_mm - cap_t + cap_t * std::sin(a));
  }
  // Make it CCW in (u, v).
  double area = 0;
  for (size_t i = 0; i < b.size(); ++i) {
    const auto& p = b[i];
    const auto& q = b[(i + 1) % b.size()];
    area += p.x() * q.y() - q.x() * p.y();
  }
  if (area < 0) std::reverse(b.begin(), b.end());
  return b;
}

}  // namespace

const std::vector<std::string>& keypointConvention() {
  static const std::vector<std::string> k = {
      "wrist",           "thumb_cmc",         "thumb_mcp",         "thumb_ip",
      "thumb_tip",       "index_finger_mcp",  "index_finger_pip",  "index_finger_dip",
      "index_finger_tip", "middle_finger_mcp", "middle_finger_pip", "middle_finger_dip",
      "middle_finger_tip", "ring_finger_mcp",  "ring_finger_pip",   "ring_finger_dip",
      "ring_finger_tip", "pinky_mcp",         "pinky_pip",         "pinky_dip",
      "pinky_tip"};
  return k;
}

int HandModel::numDofs() const { return jointOffset() + static_cast<int>(joints.size()); }

std::vector<std::string> HandModel::updateNames() const {
  std::vector<std::string> n;
  if (palm_rotation_free) n.insert(n.end(), {"palm_rx", "palm_ry", "palm_rz"});
  if (palm_translation_free) n.insert(n.end(), {"palm_tx", "palm_ty", "palm_tz"});
  for (const auto& j : joints) n.push_back(j.name);
  return n;
}

int HandModel::linkIndex(const std::string& n) const {
  for (size_t i = 0; i < links.size(); ++i)
    if (links[i].name == n) return static_cast<int>(i);
  return -1;
}

int HandModel::jointIndex(const std::string& n) const {
  for (size_t i = 0; i < joints.size(); ++i)
    if (joints[i].name == n) return static_cast<int>(i);
  return -1;
}

std::vector<std::string> HandModel::keypointNames() const {
  std::vector<std::string> out;
  for (const auto& n : keypointConvention())
    if (keypoint(n).first >= 0) out.push_back(n);
  return out;
}

std::pair<int, Eigen::Vector3d> HandModel::keypoint(const std::string& n) const {
  for (size_t i = 0; i < links.size(); ++i)
    for (const auto& k : links[i].keypoints)
      if (k.name == n) return {static_cast<int>(i), k.p_link};
  return {-1, Eigen::Vector3d::Zero()};
}

bool HandModel::isAncestorOrSelf(int ancestor, int link) const {
  for (int l = link; l >= 0; l = links[l].parent)
    if (l == ancestor) return true;
  return false;
}

HandModel HandModel::mirrored() const {
  HandModel m = *this;
  m.side = side == Side::Right ? Side::Left : Side::Right;
  const Eigen::Matrix3d S = Eigen::Vector3d(-1, 1, 1).asDiagonal();
  for (auto& l : m.links) {
    l.anchor_mm = S * l.anchor_mm;
    l.parent_R_rest = S * l.parent_R_rest * S;
    for (auto& k : l.keypoints) k.p_link = S * k.p_link;
    for (auto& p : l.boundary) p.x() = -p.x();
    std::reverse(l.boundary.begin(), l.boundary.end());
  }
  // S R(a, t) S = R(-S a, t): the mirrored joint turns about -S a by the same angle.
  for (auto& j : m.joints) j.axis = -(S * j.axis);
  // The default pose shows the mirror image: camera_R_palm' = S_cam camera_R_palm S.
  Eigen::Matrix3d R = S * default_camera_R_palm.toRotationMatrix() * S;
  m.default_camera_R_palm = Eigen::Quaterniond(R);
  m.default_camera_t_palm_mm = S * default_camera_t_palm_mm;
  return m;
}

HandModel parseModel(const std::string& text, const std::string& origin) {
  cv::FileStorage fs = openYamlText(text, origin);
  const std::string o = origin + ": ";
  HandModel m;
  m.source = origin;
  m.name = fs["name"].empty() ? origin : readString(fs["name"], o + "name");
  if (!fs["hand"].empty()) {
    std::string h = readString(fs["hand"], o + "hand");
    if (h == "right") m.side = Side::Right;
    else if (h == "left") m.side = Side::Left;
    else throw InputError(o + "hand: expected 'right' or 'left', got '" + h + "'");
  }
  cv::FileNode palm = fs["palm"];
  // cv::FileNode::operator[] asserts on a non-mapping (found by tests/fuzz): check first.
  if (!palm.empty() && !palm.isMap()) throw InputError(o + "palm: expected a mapping");
  if (!palm.empty()) {
    auto freeFlag = [&](const char* key) {
      if (palm[key].empty()) return true;
      std::string v = readString(palm[key], o + "palm." + key);
      if (v != "free" && v != "fixed")
        throw InputError(o + "palm." + key + ": expected 'free' or 'fixed', got '" + v + "'");
      return v == "free";
    };
    m.palm_rotation_free = freeFlag("rotation");
    m.palm_translation_free = freeFlag("translation");
    if (!palm["default_rotation_deg"].empty())
      m.default_camera_R_palm = Eigen::Quaterniond(
          rpyDeg(readVector3(palm["default_rotation_deg"], o + "palm.default_rotation_deg")));
    if (!palm["default_translation_mm"].empty())
      m.default_camera_t_palm_mm =
          readVector3(palm["default_translation_mm"], o + "palm.default_translation_mm");
  }
  cv::FileNode links = fs["links"];
  if (links.empty() || !links.isSeq() || links.size() == 0)
    throw InputError(o + "links: missing or empty (expected a list of links)");
  std::set<std::string> kp_seen, dof_seen;
  for (int i = 0; i < static_cast<int>(links.size()); ++i) {
    cv::FileNode n = links[i];
    std::string w = o + "links[" + std::to_string(i) + "]";
    if (!n.isMap()) throw InputError(w + ": expected a mapping");
    Link l;
    l.name = readString(n["name"], w + ".name");
    w = o + "link '" + l.name + "'";
    if (m.linkIndex(l.name) >= 0) throw InputError(w + ": name: duplicate link name");
    if (n["parent"].empty() || (n["parent"].isString() && n["parent"].string().empty())) {
      if (i != 0) throw InputError(w + ": parent: missing (only the first link is the root)");
    } else {
      std::string p = readString(n["parent"], w + ".parent");
      l.parent = m.linkIndex(p);
      if (l.parent < 0)
        throw InputError(w + ": parent: unknown link '" + p +
                         "' (parents must be listed before their children)");
    }
    l.chain = n["chain"].empty() ? (l.parent < 0 ? "palm" : l.name) : readString(n["chain"], w + ".chain");
    if (!n["anchor"].empty()) l.anchor_mm = readVector3(n["anchor"], w + ".anchor");
    if (!n["rest_rpy_deg"].empty())
      l.parent_R_rest = rpyDeg(readVector3(n["rest_rpy_deg"], w + ".rest_rpy_deg"));
    if (!n["rest_y"].empty() || !n["rest_z"].empty()) {
      // The link's y (along the bone) and z (toward the palm side) axes at rest, in
      // the parent frame; z is made orthogonal to y.
      Eigen::Vector3d y = readVector3(n["rest_y"], w + ".rest_y");
      Eigen::Vector3d z = readVector3(n["rest_z"], w + ".rest_z");
      if (y.norm() < 1e-9) throw InputError(w + ".rest_y: must not be zero");
      y.normalize();
      z -= z.dot(y) * y;
      if (z.norm() < 1e-6) throw InputError(w + ".rest_z: must not be parallel to rest_y");
      z.normalize();
      l.parent_R_rest.col(0) = y.cross(z);
      l.parent_R_rest.col(1) = y;
      l.parent_R_rest.col(2) = z;
    }
    l.length_mm = readNumber(n["length"], w + ".length");
    if (l.length_mm <= 0) throw InputError(w + ".length: must be positive");
    auto width = readNumbers(n["width"], w + ".width", 2);
    l.width_base_mm = width[0];
    l.width_tip_mm = width[1];
    if (width[0] <= 0 || width[1] <= 0) throw InputError(w + ".width: must be positive");
    l.thickness_mm = n["thickness"].empty() ? 0.8 * std::max(width[0], width[1])
                                            : readNumber(n["thickness"], w + ".thickness");
    if (!n["boundary"].empty()) {
      auto b = readNumbers(n["boundary"], w + ".boundary");
      if (b.size() < 6 || b.size() % 2)
        throw InputError(w + ".boundary: expected a flat list u0, v0, u1, v1, ... of at least 3 points");
      for (size_t k = 0; k < b.size(); k += 2) l.boundary.emplace_back(b[k], b[k + 1]);
    } else {
      l.boundary = defaultBoundary(l);
    }
    if (!n["template"].empty()) {
      const std::string t = readString(n["template"], w + ".template");
      if (t == "plane")
        l.template_plane = TemplatePlane::Plane;
      else if (t == "axial")
        l.template_plane = TemplatePlane::Axial;
      else
        throw InputError(w + ".template: '" + t + "' is not one of plane, axial");
    }
    if (!n["template_tilt"].empty()) {
      l.template_tilt = readNumber(n["template_tilt"], w + ".template_tilt");
      if (!(l.template_tilt >= 0 && l.template_tilt <= 0.95))
        throw InputError(w + ".template_tilt: must lie in [0, 0.95]");
      if (l.template_tilt > 0 && l.template_plane != TemplatePlane::Axial)
        throw InputError(w + ".template_tilt: only an axial template (template: axial) tilts");
    }
    cv::FileNode js = n["joints"];
    if (!js.empty()) {
      if (!js.isSeq()) throw InputError(w + ".joints: expected a list");
      if (l.parent < 0) throw InputError(w + ".joints: the root link has no joints (use palm:)");
      for (int k = 0; k < static_cast<int>(js.size()); ++k) {
        std::string wj = w + ".joints[" + std::to_string(k) + "]";
        if (!js[k].isMap()) throw InputError(wj + ": expected a mapping {name, axis, min_deg, max_deg}");
        Joint j;
        j.name = readString(js[k]["name"], wj + ".name");
        wj = w + ": joint '" + j.name + "'";
        if (!dof_seen.insert(j.name).second) throw InputError(wj + ": name: duplicate DOF name");
        j.axis = readVector3(js[k]["axis"], wj + ".axis");
        if (j.axis.norm() < 1e-9) throw InputError(wj + ".axis: must not be zero");
        j.axis.normalize();
        j.min_rad = readNumber(js[k]["min_deg"], wj + ".min_deg") * kDeg;
        j.max_rad = readNumber(js[k]["max_deg"], wj + ".max_deg") * kDeg;
        if (j.min_rad > j.max_rad)
          throw InputError(wj + ": min_deg " + std::to_string(j.min_rad / kDeg) +
                           " is greater than max_deg " + std::to_string(j.max_rad / kDeg));
        j.rest_rad = js[k]["rest_deg"].empty() ? std::clamp(0.0, j.min_rad, j.max_rad)
                                               : readNumber(js[k]["rest_deg"], wj + ".rest_deg") * kDeg;
        if (j.rest_rad < j.min_rad || j.rest_rad > j.max_rad)
          throw InputError(wj + ".rest_deg: outside [min_deg, max_deg]");
        j.link = i;
        l.joints.push_back(static_cast<int>(m.joints.size()));
        m.joints.push_back(j);
      }
    }
    cv::FileNode ks = n["keypoints"];
    if (!ks.empty()) {
      if (!ks.isSeq()) throw InputError(w + ".keypoints: expected a list");
      for (int k = 0; k < static_cast<int>(ks.size()); ++k) {
        std::string wk = w + ".keypoints[" + std::to_string(k) + "]";
        if (!ks[k].isMap()) throw InputError(wk + ": expected a mapping {name, at}");
        Keypoint kp;
        kp.name = readString(ks[k]["name"], wk + ".name");
        const auto& conv = keypointConvention();
        if (std::find(conv.begin(), conv.end(), kp.name) == conv.end())
          throw InputError(wk + ".name: '" + kp.name + "' is not one of the 21 keypoint names");
        if (!kp_seen.insert(kp.name).second) throw InputError(wk + ".name: duplicate keypoint");
        kp.p_link = readVector3(ks[k]["at"], wk + ".at");
        l.keypoints.push_back(kp);
      }
    }
    m.links.push_back(std::move(l));
  }
  cv::FileNode cs = fs["couplings"];
  if (!cs.empty()) {
    if (!cs.isSeq()) throw InputError(o + "couplings: expected a list");
    for (int k = 0; k < static_cast<int>(cs.size()); ++k) {
      const std::string w = o + "couplings[" + std::to_string(k) + "]";
      if (!cs[k].isMap()) throw InputError(w + ": expected a mapping {joint, follows, ratio, sigma_deg}");
      JointCoupling c;
      const std::string a = readString(cs[k]["joint"], w + ".joint");
      const std::string b = readString(cs[k]["follows"], w + ".follows");
      c.joint = m.jointIndex(a);
      c.follows = m.jointIndex(b);
      if (c.joint < 0) throw InputError(w + ".joint: no joint named '" + a + "' in the model");
      if (c.follows < 0) throw InputError(w + ".follows: no joint named '" + b + "' in the model");
      if (c.joint == c.follows) throw InputError(w + ": a joint cannot follow itself");
      c.ratio = readNumber(cs[k]["ratio"], w + ".ratio");
      if (!(std::abs(c.ratio) <= 10)) throw InputError(w + ".ratio: expected a number in -10..10");
      c.sigma_rad = readNumber(cs[k]["sigma_deg"], w + ".sigma_deg") * kDeg;
      if (!(c.sigma_rad > 0 && c.sigma_rad < 10)) throw InputError(w + ".sigma_deg: expected a positive angle");
      m.couplings.push_back(c);
    }
  }
  return m;
}

HandModel loadModel(const std::string& path) { return parseModel(readTextFile(path), path); }

HandModel loadModelForHand(const std::string& path, const std::string& hand) {
  HandModel m = loadModel(path);
  if (hand.empty()) return m;
  if (hand != "left" && hand != "right")
    throw InputError("--hand: expected 'left' or 'right', got '" + hand + "'");
  Side want = hand == "left" ? Side::Left : Side::Right;
  return want == m.side ? m : m.mirrored();
}

}  // namespace digiteyes
