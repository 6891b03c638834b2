#include "core/visibility.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <sstream>

#include "core/error.hpp"
#include "core/geometry.hpp"

namespace digiteyes {

namespace {

constexpr double kPi = M_PI;
constexpr double kTwoPi = 2 * M_PI;
constexpr double kZNearMm = 1.0;         // templates are clipped to z >= this before projecting
constexpr double kAxisTolerance = 1e-6;  // |cos| / |sin| for "in the plane" / "parallel"
constexpr double kContactMm = 1e-6;      // points this close to a plane touch it

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
// General 2D geometry (hulls, clipping, areas, separating axes): core/geometry.
using namespace geom;

// Does [lo, hi] (any reals) meet [r0, r1] modulo 2 pi? The largest shift m with
// lo + 2 pi m <= r1 is the only one that can work.
bool meetsModulo(double lo, double hi, double r0, double r1) {
  if (r1 < r0 || hi < lo) return false;
  const double m = std::floor((r1 - lo) / kTwoPi);
  return hi + m * kTwoPi >= r0;
}

unsigned swapBits(unsigned b) { return ((b & 1u) << 1) | ((b & 2u) >> 1); }

}  // namespace

// ---------------------------------------------------------------------------
// Names

Relation swapRelation(Relation r) { return relationFromBits(swapBits(relationBits(r))); }

const char* relationName(Relation r) {
  switch (r) {
    case Relation::Disjoint:
      return "disjoint";
    case Relation::AOccludesB:
      return "A>>B";
    case Relation::BOccludesA:
      return "B>>A";
    case Relation::Ambiguous:
      return "ambiguous";
  }
  return "?";
}

const char* ruleName(VisibilityRule r) {
  switch (r) {
    case VisibilityRule::Extent:
      return "extent";
    case VisibilityRule::Revolute:
      return "revolute (Eq. 5)";
    case VisibilityRule::WithinChain:
      return "within chain (Eq. 6)";
    case VisibilityRule::ChainPlanes:
      return "chain planes (Fig. 7a/b)";
    case VisibilityRule::PalmVolume:
      return "palm volume";
    case VisibilityRule::TemplatePlanes:
      return "template planes (App. A, Fig. 7c/d)";
    case VisibilityRule::Culled:
      return "culled";
  }
  return "?";
}

const char* chainCaseName(ChainCase c) {
  switch (c) {
    case ChainCase::SeparatedBoth:
      return "a";
    case ChainCase::OneCrosses:
      return "b";
    case ChainCase::BothCross:
      return "c";
  }
  return "?";
}

std::vector<int> VisibilityOrder::positions() const {
  std::vector<int> p(num_links, -1);
  for (size_t i = 0; i < order.size(); ++i) p[order[i]] = static_cast<int>(i);
  return p;
}

// ---------------------------------------------------------------------------
// Eq. 4 / 5

RevoluteView revoluteView(const Vec3& joint_axis, const Vec3& joint_origin, const Vec3& a_direction,
                          const Vec3& b_direction, const Vec3& camera_centre) {
  const Vec3 n = joint_axis.normalized();
  auto inPlane = [&](const Vec3& v) { return (v - n.dot(v) * n).normalized(); };
  const Vec3 a = inPlane(a_direction), b = inPlane(b_direction);
  const Vec3 e = camera_centre - joint_origin;
  RevoluteView r;
  const double en = e.norm();
  r.theta_n = en > 0 ? std::asin(std::clamp(n.dot(e) / en, -1.0, 1.0)) : 0;
  const Vec3 ev = e - n.dot(e) * n;
  r.theta_j = std::atan2(n.dot(a.cross(b)), a.dot(b));
  r.theta_v = ev.norm() > 1e-12 * std::max(1.0, en) ? std::atan2(n.dot(a.cross(ev)), a.dot(ev)) : 0;
  return r;
}

Relation revoluteRelation(double theta_j_lo, double theta_j_hi, double theta_v0, double d_v,
                          double theta_n0, double d_n, double phi_n, bool a_crosses,
                          bool b_crosses) {
  // I_n must meet [-phi_n, phi_n]; else the view is too steep to the joint plane.
  if (std::abs(theta_n0) - std::abs(d_n) > phi_n) return Relation::Disjoint;
  // Split I_v into its parts with theta_v >= 0 and theta_v <= 0 (on the circle).
  double pos_min = kInf, pos_max = -kInf, neg_min = kInf, neg_max = -kInf;
  const double dv = std::abs(d_v);
  if (dv >= kPi) {
    pos_min = 0, pos_max = kPi, neg_min = -kPi, neg_max = 0;
  } else {
    const double lo = theta_v0 - dv, hi = theta_v0 + dv;
    for (int k = -1; k <= 1; ++k) {
      const double a = lo + k * kTwoPi, b = hi + k * kTwoPi;
      const double p0 = std::max(a, 0.0), p1 = std::min(b, kPi);
      if (p0 <= p1) pos_min = std::min(pos_min, p0), pos_max = std::max(pos_max, p1);
      const double n0 = std::max(a, -kPi), n1 = std::min(b, 0.0);
      if (n0 <= n1) neg_min = std::min(neg_min, n0), neg_max = std::max(neg_max, n1);
    }
  }
  // Which quadrants of the two joint planes the camera can be in (Fig. 7 (a) with
  // the joint line as the dividing line): S_b (B >> A), S_a (A >> B), and the two
  // disjoint ones, W (between A and B) and W' (opposite it).
  bool s_b = false, s_a = false, w = false, w2 = false;
  auto meets = [&](double r0, double r1) { return meetsModulo(theta_j_lo, theta_j_hi, r0, r1); };
  if (pos_max >= pos_min) {                // theta_v > 0 (Eq. 5, first rows)
    s_b = s_b || meets(0, pos_max);        // I_j meets [0, theta_v + d_v]
    s_a = s_a || meets(pos_min - kPi, 0);  // I_j meets [theta_v - d_v - pi, 0]
    w = w || meets(pos_min, kPi);
    w2 = w2 || meets(-kPi, pos_max - kPi);
  }
  if (neg_max >= neg_min) {                // theta_v < 0
    s_b = s_b || meets(neg_min, 0);        // I_j meets [theta_v - d_v, 0]
    s_a = s_a || meets(0, neg_max + kPi);  // I_j meets [0, theta_v + d_v + pi]
    w = w || meets(-kPi, neg_max);
    w2 = w2 || meets(neg_min + kPi, kPi);
  }
  unsigned bits = (s_a ? 1u : 0u) | (s_b ? 2u : 0u);
  // Template parts past the joint line lie in the opposite half-planes -A, -B,
  // which see the quadrants differently: (A, -B) is ordered in W and W', as is
  // (-A, B) the other way round, and (-A, -B) swaps S_a and S_b.
  if (b_crosses) bits |= (w ? 1u : 0u) | (w2 ? 2u : 0u);
  if (a_crosses) bits |= (w2 ? 1u : 0u) | (w ? 2u : 0u);
  if (a_crosses && b_crosses) bits |= (s_b ? 1u : 0u) | (s_a ? 2u : 0u);
  return relationFromBits(bits);
}

// ---------------------------------------------------------------------------
// Eq. 6

Relation withinChainRelation(Relation r12, Relation r23) {
  // 1 >> 3 is possible only if 1 >> 2 or 2 >> 3 is; 3 >> 1 only if 2 >> 1 or 3 >> 2
  // is (convex planar chain: a ray enters through one link and leaves through
  // the other, so the camera is outside the first link's line and inside the
  // second's; some joint in between sees the same).
  const unsigned b12 = relationBits(r12), b23 = relationBits(r23);
  unsigned bits = 0;
  if ((b12 & 1u) || (b23 & 1u)) bits |= 1;
  if ((b12 & 2u) || (b23 & 2u)) bits |= 2;
  return relationFromBits(bits);
}

// ---------------------------------------------------------------------------
// Fig. 7

namespace {

// What one plane says about (own = A, other = B): the set of possible outcomes,
// 3 = no information. `separated` = the ranges do not overlap (the other chain
// does not cross this plane's chain slab).
unsigned planeBits(const PlaneTestInput& p, bool& separated) {
  separated = false;
  const double cam_lo = p.camera - p.camera_motion, cam_hi = p.camera + p.camera_motion;
  if (p.own.hi < p.other.lo) {  // the other chain lies above the own chain's slab
    separated = true;
    unsigned allowed = 3;
    if (cam_lo > p.own.hi) allowed &= 2u;    // camera on the other's side of a separating plane
    if (cam_hi < p.other.lo) allowed &= 1u;  // camera on the own side of a separating plane
    return allowed;
  }
  if (p.other.hi < p.own.lo) {  // below
    separated = true;
    unsigned allowed = 3;
    if (cam_hi < p.own.lo) allowed &= 2u;
    if (cam_lo > p.other.hi) allowed &= 1u;
    return allowed;
  }
  return 3;
}

}  // namespace

ChainPairResult chainPlanesRelation(const PlaneTestInput& plane1, const PlaneTestInput& plane2) {
  bool s1 = false, s2 = false;
  const unsigned b1 = planeBits(plane1, s1);
  unsigned b2 = planeBits(plane2, s2);
  b2 = swapBits(b2);  // plane 2's own chain is chain 2
  ChainPairResult r;
  r.kase = s1 && s2 ? ChainCase::SeparatedBoth
                    : (s1 || s2 ? ChainCase::OneCrosses : ChainCase::BothCross);
  r.relation = relationFromBits(b1 & b2);
  return r;
}

Relation fig7dRule(const Vec3& plane_normal, const std::vector<Vec3>& chain1_points,
                   const std::vector<Vec3>& chain2_polyline, const Vec3& camera_centre) {
  if (chain1_points.empty() || chain2_polyline.size() < 2) return Relation::Disjoint;
  const Vec3 n = plane_normal.normalized();
  Vec3 p0 = Vec3::Zero();
  for (const auto& p : chain1_points) p0 += p;
  p0 /= double(chain1_points.size());
  // Where chain 2 first pierces the plane.
  bool found = false;
  Vec3 x = Vec3::Zero();
  for (size_t i = 0; i + 1 < chain2_polyline.size() && !found; ++i) {
    double da = n.dot(chain2_polyline[i] - p0), db = n.dot(chain2_polyline[i + 1] - p0);
    if ((da <= 0 && db > 0) || (da >= 0 && db < 0) || (da == 0 && db == 0)) {
      double t = da == db ? 0 : da / (da - db);
      x = chain2_polyline[i] + t * (chain2_polyline[i + 1] - chain2_polyline[i]);
      found = true;
    }
  }
  if (!found) return Relation::Disjoint;
  const Vec3 cam_in_plane = camera_centre - n.dot(camera_centre - p0) * n;
  Vec3 e1 = n.unitOrthogonal(), e2 = n.cross(e1);
  auto to2 = [&](const Vec3& p) { return Vec2(e1.dot(p - p0), e2.dot(p - p0)); };
  std::vector<Vec2> pts;
  for (const auto& p : chain1_points) pts.push_back(to2(p));
  const std::vector<Vec2> hull = convexHull(pts);
  const Vec2 a = to2(cam_in_plane), b = to2(x);
  if (pointInConvex(hull, b)) return Relation::Ambiguous;  // chain 2 pierces chain 1 itself
  bool through = pointInConvex(hull, a);
  for (size_t i = 0; i < hull.size() && !through; ++i)
    through = segmentsIntersect(a, b, hull[i], hull[(i + 1) % hull.size()]);
  return through ? Relation::AOccludesB : Relation::BOccludesA;
}

// ---------------------------------------------------------------------------
// Graph algorithms

std::vector<int> dfsOrder(int n, const std::vector<int>& visit_order,
                          const std::function<bool(int, int)>& will_occlude) {
  enum Color : uint8_t { kWhite, kGray, kBlack };
  std::vector<uint8_t> color(n, kWhite);
  std::vector<int> queue;  // LIFO: the last enqueued vertex is the most visible
  queue.reserve(n);
  std::function<void(int)> visit = [&](int u) {
    color[u] = kGray;
    for (int v : visit_order)
      if (color[v] == kWhite && will_occlude(u, v)) visit(v);
    color[u] = kBlack;
    queue.push_back(u);
  };
  for (int u : visit_order)
    if (color[u] == kWhite) visit(u);
  std::reverse(queue.begin(), queue.end());
  return queue;
}

std::vector<std::vector<int>> occlusionCycles(int n, const std::vector<OcclusionEdge>& edges) {
  std::vector<std::vector<int>> adj(n);
  for (const auto& e : edges) adj[e.occluder].push_back(e.occluded);
  std::vector<int> index(n, -1), low(n, 0), stack;
  std::vector<bool> on(n, false);
  std::vector<std::vector<int>> out;
  int counter = 0;
  std::function<void(int)> strong = [&](int v) {
    index[v] = low[v] = counter++;
    stack.push_back(v);
    on[v] = true;
    for (int w : adj[v]) {
      if (index[w] < 0) {
        strong(w);
        low[v] = std::min(low[v], low[w]);
      } else if (on[w]) {
        low[v] = std::min(low[v], index[w]);
      }
    }
    if (low[v] == index[v]) {
      std::vector<int> comp;
      int w;
      do {
        w = stack.back();
        stack.pop_back();
        on[w] = false;
        comp.push_back(w);
      } while (w != v);
      if (comp.size() > 1) {
        std::sort(comp.begin(), comp.end());
        out.push_back(comp);
      }
    }
  };
  for (int v = 0; v < n; ++v)
    if (index[v] < 0) strong(v);
  return out;
}

std::optional<std::vector<int>> alternativeOrder(const VisibilityOrder& v, int a, int b) {
  const int n = v.num_links;
  if (a < 0 || b < 0 || a >= n || b >= n || a == b || static_cast<int>(v.order.size()) != n)
    return std::nullopt;
  const std::vector<int> pos = v.positions();
  // Force the pair the other way round, then a topological sort that prefers
  // the current order (Kahn's algorithm, smallest current position first).
  const int first = pos[a] < pos[b] ? b : a, second = first == a ? b : a;
  std::vector<std::vector<int>> adj(n);
  std::vector<int> indeg(n, 0);
  auto add = [&](int x, int y) {
    adj[x].push_back(y);
    ++indeg[y];
  };
  for (const auto& e : v.edges) add(e.occluder, e.occluded);
  add(first, second);
  std::vector<int> out;
  std::vector<bool> done(n, false);
  for (int step = 0; step < n; ++step) {
    int best = -1;
    for (int u = 0; u < n; ++u)
      if (!done[u] && indeg[u] == 0 && (best < 0 || pos[u] < pos[best])) best = u;
    if (best < 0) return std::nullopt;  // the swap closes a cycle
    done[best] = true;
    out.push_back(best);
    for (int w : adj[best]) --indeg[w];
  }
  return out;
}

std::vector<std::vector<int>> alternativeOrders(const VisibilityOrder& v) {
  std::vector<std::vector<int>> out;
  for (const auto& amb : v.ambiguities)
    if (auto o = alternativeOrder(v, amb.a, amb.b)) out.push_back(*o);
  return out;
}

std::vector<std::string> orderNames(const HandModel& model, const std::vector<int>& order) {
  std::vector<std::string> out;
  out.reserve(order.size());
  for (int l : order) out.push_back(model.links[l].name);
  return out;
}

OcclusionEvent occlusionEvent(const HandModel& model, const VisibilityOrder& prev,
                              const VisibilityOrder& cur) {
  OcclusionEvent ev;
  const int n = cur.num_links;
  if (prev.num_links != n || static_cast<int>(prev.order.size()) != n) {
    ev.order_changed = ev.graph_changed = !prev.order.empty() || prev.num_links != n;
    if (ev.order_changed) ev.description = "occlusion event: no comparable previous order";
    return ev;
  }
  ev.order_changed = prev.order != cur.order;
  const std::vector<int> pp = prev.positions(), pc = cur.positions();
  for (int x = 0; x < n; ++x)
    for (int y = x + 1; y < n; ++y) {
      const Relation rp = prev.relationOf(x, y), rc = cur.relationOf(x, y);
      if (rp != rc) {
        ev.graph_changed = true;
        auto edgeOf = [](Relation r, int u, int w, VisibilityRule rule,
                         std::vector<OcclusionEdge>& to) {
          if (r == Relation::AOccludesB) to.push_back({u, w, rule});
          if (r == Relation::BOccludesA) to.push_back({w, u, rule});
        };
        if (rp == Relation::AOccludesB || rp == Relation::BOccludesA) {
          if (rc != rp) edgeOf(rp, x, y, prev.ruleOf(x, y), ev.edges_removed);
        }
        if (rc == Relation::AOccludesB || rc == Relation::BOccludesA)
          edgeOf(rc, x, y, cur.ruleOf(x, y), ev.edges_added);
        if (rp == Relation::Ambiguous) ev.ambiguities_removed.push_back({x, y});
        if (rc == Relation::Ambiguous) ev.ambiguities_added.push_back({x, y});
      }
      if (rp == Relation::Disjoint && rc == Relation::Disjoint) continue;
      if ((pp[x] < pp[y]) != (pc[x] < pc[y]))
        ev.swapped.push_back(pc[x] < pc[y] ? std::make_pair(x, y) : std::make_pair(y, x));
    }
  if (!ev.happened()) return ev;
  std::ostringstream s;
  s << "occlusion event:";
  const auto& L = model.links;
  auto name = [&](int l) -> const std::string& { return L[l].name; };
  int items = 0;
  const int kMaxItems = 8;
  auto item = [&](const std::string& text) {
    if (items < kMaxItems) s << (items ? "; " : " ") << text;
    ++items;
  };
  for (const auto& [x, y] : ev.swapped) {
    std::string why;
    Relation r = cur.relationOf(x, y);
    if (r == Relation::AOccludesB)
      why = " (" + name(x) + " will-occlude " + name(y) + ", " + ruleName(cur.ruleOf(x, y)) + ")";
    else if (r == Relation::Ambiguous)
      why = " (ambiguous)";
    item(name(x) + " now before " + name(y) + why);
  }
  for (const auto& e : ev.edges_added)
    item("+" + name(e.occluder) + ">>" + name(e.occluded) + " [" + ruleName(e.rule) + "]");
  for (const auto& e : ev.edges_removed) item("-" + name(e.occluder) + ">>" + name(e.occluded));
  for (const auto& [x, y] : ev.ambiguities_added) item("ambiguous " + name(x) + "~" + name(y));
  for (const auto& [x, y] : ev.ambiguities_removed) item("resolved " + name(x) + "~" + name(y));
  if (items == 0) item(ev.order_changed ? "order changed" : "graph changed");
  if (items > kMaxItems) s << "; +" << (items - kMaxItems) << " more";
  ev.description = s.str();
  return ev;
}

// ---------------------------------------------------------------------------
// The analyzer

namespace {

// Per-frame template outlines have at most this many vertices: an outer
// approximation of each boundary's convex hull (cost is quadratic in it).
constexpr int kShapeVertices = 10;

struct LinkStatic {
  std::vector<Vec2> hull;        // convex hull of the template boundary (u, v), CCW
  std::vector<Vec2> shape;       // outer approximation of the hull used per frame
  Vec2 centroid = Vec2::Zero();  // of the hull's vertices, template coordinates
  double z = 0;                  // the template plane's offset along the link's z axis, mm
  std::vector<int> path_joints;  // joints from the root to this link, root first, inclusive
  int chain = -1;                // index into chains, -1 for links outside every chain (the root)
  int hinge_joint = -1;          // Eq. 5 applies with the parent through this joint
  int depth = 0;                 // tree depth
};

struct ChainStatic {
  std::string name;
  std::vector<int> links;  // model order (parents first)
  bool is_path = false;    // links[i].parent == links[i - 1]
  int normal_joint = -1;   // the chain plane's normal is this joint's axis (first hinge)
  int tip_link = -1;       // the link farthest from the base
};

struct LinkFrame {
  std::vector<Vec3> v;  // outline, camera frame, clipped to z >= kZNearMm
  std::vector<Vec2> w;  // normalised image coordinates of v
  Vec3 n = Vec3::UnitZ(), origin = Vec3::Zero(), centroid = Vec3::Zero();
  double radius = 0, zmin = 0, zmax = 0, kmax = 1;
  double delta_mm = 0;  // bound on the displacement of any template point
  Box box;              // image extent of the motion image (normalised), absolute motion
  SatPoly sat;          // w prepared for separating-axis tests
  bool visible = false;
};

struct ChainFrame {
  Vec3 normal = Vec3::UnitX();
  SlabRange own;  // along its own normal, grown by its motion relative to the palm
  bool own_done = false;
};

// Motion along a fixed direction n of points moved by a set of revolute joints,
// to first order per joint, |(n x a_k) . (p - o_k)| dq_k, plus a bound on the
// second-order terms of their composition, (sum dq)^2 / 2 times the point's
// largest distance to a joint origin (bounded by |p - o_1| + the origins'
// spread, so a point on the joints, like a knuckle's contact, does not move).
struct AlongTerms {
  std::vector<Vec3> w;
  std::vector<double> c, d;
  double sum = 0, spread = 0;
  Vec3 o1 = Vec3::Zero();
  double eval(const Vec3& p) const {
    double f = 0;
    for (size_t i = 0; i < w.size(); ++i) f += d[i] * std::abs(w[i].dot(p) - c[i]);
    return w.empty() ? 0.0 : f + 0.5 * sum * sum * ((p - o1).norm() + spread);
  }
};

}  // namespace

struct VisibilityAnalyzer::Impl {
  HandModel model;
  VisibilityConfig cfg;
  int n = 0;
  int root = 0;
  std::vector<LinkStatic> ls;
  std::vector<ChainStatic> chains;
  std::vector<int> lca;  // n x n

  // Per frame.
  const Pose* pose = nullptr;
  Pose own_pose;
  std::vector<double> dq;            // per joint motion bound, rad
  std::vector<double> dq_lo, dq_hi;  // the clamped interval: [q - dq_lo, q + dq_hi]
  double dw = 0, dt = 0;             // palm rotation (rad) and translation (mm) bounds
  Vec3 t_palm = Vec3::Zero();
  std::vector<LinkFrame> lf;
  std::vector<ChainFrame> cf;
  std::vector<uint8_t> hinge_bits;     // per link: Eq. 5 bits (parent = A)
  std::vector<uint8_t> hinge_crosses;  // per link: a template reaches past its joint line
  std::vector<int16_t> chain_pair;     // nc x nc: bits, -1 = not computed
  std::vector<int16_t> palm_chain;     // per chain: bits, -1 = not computed
  std::vector<ChainPairInfo> chain_info;
  // Cached image box of the camera.
  Camera cached_cam;
  bool have_cam = false;
  Box image_box;
  // Scratch.
  std::vector<double> f_near, f_far;
  std::vector<Vec3> clip3;
  std::vector<Vec2> clip2, palm_hull2;
  std::vector<int> path_all;
  AlongTerms along;

  void build();
  void checkHinges();
  void beginFrame(const Camera& camera, const HandState& state, const Eigen::VectorXd& velocity,
                  const Pose* p);
  void prepareAlong(const Vec3& nrm, const int* joints, int count, AlongTerms& t) const;
  double sharedCameraMotion(int lca_link) const;
  // A point inside the template (camera frame), valid even when the outline is culled.
  Vec3 inside(int l) const {
    return pose->camera_T_link[l] * Vec3(ls[l].centroid.x(), ls[l].centroid.y(), ls[l].z);
  }
  double pairMargin(int a, int b) const;
  unsigned hingeRelation(int child);
  unsigned withinChain(int a, int b, bool& applicable) const;
  SlabRange chainRange(int c, const Vec3& nrm, size_t jstart);
  unsigned chainPairBits(int c1, int c2);
  unsigned palmChainBits(int c);
  unsigned templateBits(int a, int b, double margin);
  unsigned splitBits(int ref, int tgt, const int* path_ref, int nref, double mu_shared,
                     double margin);
  VisibilityOrder compute(const Camera& camera, const HandState& state,
                          const Eigen::VectorXd& velocity, const Pose* p,
                          const VisibilityOrder* previous);
};

void VisibilityAnalyzer::Impl::build() {
  n = static_cast<int>(model.links.size());
  if (n == 0) throw InputError(model.source + ": model has no links");
  ls.assign(n, {});
  for (int i = 0; i < n; ++i) {
    const Link& l = model.links[i];
    if (l.parent < 0) root = i;
    ls[i].hull = convexHull(l.boundary);
    if (ls[i].hull.size() < 3)
      throw InputError(model.source + ": link '" + l.name +
                       "': template boundary encloses no area");
    if (l.parent >= 0) {
      ls[i].path_joints = ls[l.parent].path_joints;
      ls[i].depth = ls[l.parent].depth + 1;
    }
    for (int j : l.joints) ls[i].path_joints.push_back(j);
  }
  // Joint contact points on each template: its own origin and children's anchors
  // lying on its plane; the outline keeps them exactly.
  for (int i = 0; i < n; ++i) {
    std::vector<Vec2> protect{Vec2::Zero()};
    for (int c = 0; c < n; ++c) {
      const Link& lc = model.links[c];
      if (lc.parent == i && std::abs(lc.anchor_mm.z()) < 1e-9)
        protect.push_back(lc.anchor_mm.head<2>());
    }
    ls[i].shape = outerSimplify(ls[i].hull, kShapeVertices, protect);
    for (const auto& h : ls[i].hull) ls[i].centroid += h;
    ls[i].centroid /= double(ls[i].hull.size());
  }
  lca.assign(static_cast<size_t>(n) * n, 0);
  for (int a = 0; a < n; ++a)
    for (int b = 0; b < n; ++b) {
      int x = a, y = b;
      while (ls[x].depth > ls[y].depth) x = model.links[x].parent;
      while (ls[y].depth > ls[x].depth) y = model.links[y].parent;
      while (x != y) x = model.links[x].parent, y = model.links[y].parent;
      lca[static_cast<size_t>(a) * n + b] = x;
    }
  // Chains: links grouped by their chain name, the root excluded.
  for (int i = 0; i < n; ++i) {
    if (i == root) continue;
    const std::string& name = model.links[i].chain;
    auto it = std::find_if(chains.begin(), chains.end(),
                           [&](const ChainStatic& c) { return c.name == name; });
    if (it == chains.end()) {
      chains.push_back({name, {}, false, -1, -1});
      it = chains.end() - 1;
    }
    it->links.push_back(i);
    ls[i].chain = static_cast<int>(it - chains.begin());
  }
  const Pose p = forwardKinematics(model, HandState::rest(model));
  for (auto& c : chains) {
    c.is_path = true;
    for (size_t k = 1; k < c.links.size(); ++k)
      if (model.links[c.links[k]].parent != c.links[k - 1]) c.is_path = false;
    int deepest = c.links.front();
    for (int l : c.links)
      if (ls[l].depth > ls[deepest].depth) deepest = l;
    c.tip_link = deepest;
    for (int l : c.links) {
      for (int j : model.links[l].joints) {
        const Vec3 nl = p.camera_T_link[l].linear().col(2);
        if (std::abs(p.joint_axis_camera[j].dot(nl)) < kAxisTolerance) {
          c.normal_joint = j;
          break;
        }
      }
      if (c.normal_joint >= 0) break;
    }
  }
  if (!cfg.plane_z_mm.empty()) {
    if (static_cast<int>(cfg.plane_z_mm.size()) != n)
      throw InputError("visibility config: plane_z_mm has " +
                       std::to_string(cfg.plane_z_mm.size()) + " entries, the model '" +
                       model.name + "' has " + std::to_string(n) + " links");
    for (int i = 0; i < n; ++i) {
      if (!std::isfinite(cfg.plane_z_mm[i]))
        throw InputError("visibility config: plane_z_mm[" + std::to_string(i) + "] is not finite");
      ls[i].z = cfg.plane_z_mm[i];
    }
  }
  checkHinges();
  lf.assign(n, {});
  cf.assign(chains.size(), {});
  hinge_bits.assign(n, 0);
  hinge_crosses.assign(n, 0);
  dq.assign(model.joints.size(), 0);
  dq_lo.assign(model.joints.size(), 0);
  dq_hi.assign(model.joints.size(), 0);
}

// Eq. 5 needs a hinge whose axis lies in both template planes (through the
// joint origin); other joints of the child may only spin a template in its own
// plane (before the hinge in the parent's, after it in the child's). Checked at
// the limits of those spins. Templates reaching past the joint line are handled
// per frame (revoluteRelation's a_crosses / b_crosses).
void VisibilityAnalyzer::Impl::checkHinges() {
  const HandState rest = HandState::rest(model);
  for (int b = 0; b < n; ++b) {
    const Link& lb = model.links[b];
    if (lb.parent < 0 || lb.joints.empty()) continue;
    const int a = lb.parent;
    // A template moved off its link's plane no longer contains the joint line.
    if (ls[a].z != 0 || ls[b].z != 0) continue;
    for (size_t hk = 0; hk < lb.joints.size(); ++hk) {
      const int k = lb.joints[hk];
      std::vector<int> others;
      for (int j : lb.joints)
        if (j != k) others.push_back(j);
      const int sampled = std::min<int>(static_cast<int>(others.size()), 4);
      const int combos = 1 << sampled;
      bool ok = true;
      for (int c = -1; c < combos && ok; ++c) {
        HandState s = rest;
        if (c >= 0)
          for (int o = 0; o < sampled; ++o) {
            const Joint& jo = model.joints[others[o]];
            s.joints_rad[others[o]] = (c >> o) & 1 ? jo.max_rad : jo.min_rad;
          }
        for (double qk :
             {model.joints[k].min_rad, model.joints[k].rest_rad, model.joints[k].max_rad}) {
          s.joints_rad[k] = qk;
          const Pose p = forwardKinematics(model, s);
          const Vec3 nj = p.joint_axis_camera[k], oj = p.joint_origin_camera[k];
          const Vec3 na = p.camera_T_link[a].linear().col(2),
                     nb = p.camera_T_link[b].linear().col(2);
          if (std::abs(nj.dot(na)) > kAxisTolerance || std::abs(nj.dot(nb)) > kAxisTolerance ||
              std::abs(na.dot(oj - p.camera_T_link[a].translation())) > 1e-6) {
            ok = false;
            break;
          }
          for (size_t o = 0; o < lb.joints.size(); ++o) {
            if (o == hk) continue;
            const Vec3 want =
                o < hk ? na : nb;  // spins before the hinge turn in A's plane, after it in B's
            if (p.joint_axis_camera[lb.joints[o]].cross(want).norm() > kAxisTolerance) ok = false;
          }
          if (!ok) break;
        }
      }
      if (ok) {
        ls[b].hinge_joint = k;
        break;
      }
    }
  }
}

void VisibilityAnalyzer::Impl::beginFrame(const Camera& camera, const HandState& state,
                                          const Eigen::VectorXd& velocity, const Pose* p) {
  const int nd = model.numDofs();
  if (velocity.size() != 0 && velocity.size() != nd)
    throw InputError("visibility: velocity has " + std::to_string(velocity.size()) +
                     " entries, the model '" + model.name + "' has " + std::to_string(nd) +
                     " DOFs");
  if (state.joints_rad.size() != static_cast<int>(model.joints.size()))
    throw InputError("visibility: state has " + std::to_string(state.joints_rad.size()) +
                     " joint angles, model '" + model.name + "' has " +
                     std::to_string(model.joints.size()));
  if (!state.allFinite() || (velocity.size() && !velocity.allFinite()))
    throw InputError("visibility: state or velocity is not finite");
  const double g = cfg.velocity_gain;
  dw = dt = 0;
  if (model.palm_rotation_free)
    dw = cfg.palm_rotation_bound_rad +
         g * (velocity.size() ? velocity.segment<3>(model.rotationOffset()).norm() : 0.0);
  if (model.palm_translation_free)
    dt = cfg.palm_translation_bound_mm +
         g * (velocity.size() ? velocity.segment<3>(model.translationOffset()).norm() : 0.0);
  for (size_t k = 0; k < model.joints.size(); ++k) {
    const Joint& j = model.joints[k];
    const double d =
        cfg.joint_bound_rad +
        g * (velocity.size() ? std::abs(velocity[model.jointOffset() + static_cast<int>(k)]) : 0.0);
    const double q = state.joints_rad[k];
    // The interval is clamped to the limits (the solver clamps the state to them).
    dq_lo[k] = std::clamp(q - j.min_rad, 0.0, d);
    dq_hi[k] = std::clamp(j.max_rad - q, 0.0, d);
    dq[k] = std::max(dq_lo[k], dq_hi[k]);
  }
  if (p) {
    pose = p;
  } else {
    own_pose = forwardKinematics(model, state);
    pose = &own_pose;
  }
  if (static_cast<int>(pose->camera_T_link.size()) != n)
    throw InputError("visibility: pose does not match the model");
  t_palm = pose->camera_T_link[root].translation();

  if (cfg.cull_outside_image) {
    const bool same = have_cam && cached_cam.fx == camera.fx && cached_cam.fy == camera.fy &&
                      cached_cam.cx == camera.cx && cached_cam.cy == camera.cy &&
                      cached_cam.k1 == camera.k1 && cached_cam.k2 == camera.k2 &&
                      cached_cam.p1 == camera.p1 && cached_cam.p2 == camera.p2 &&
                      cached_cam.k3 == camera.k3 && cached_cam.width == camera.width &&
                      cached_cam.height == camera.height;
    if (!same) {
      image_box = Box();
      const double W = camera.width, H = camera.height;
      for (double x : {0.0, W / 2, W})
        for (double y : {0.0, H / 2, H}) {
          const Vec3 r = camera.unproject(Vec2(x - 0.5, y - 0.5));
          image_box.add(Vec2(r.x() / r.z(), r.y() / r.z()));
        }
      image_box.grow(0.05 * image_box.diagonal());
      cached_cam = camera;
      have_cam = true;
    }
  }

  for (int l = 0; l < n; ++l) {
    LinkFrame& f = lf[l];
    const Eigen::Isometry3d& T = pose->camera_T_link[l];
    f.v.clear();
    bool behind = false;
    for (const auto& h : ls[l].shape) {
      f.v.push_back(T * Vec3(h.x(), h.y(), ls[l].z));
      behind = behind || f.v.back().z() < kZNearMm;
    }
    if (behind) {
      std::vector<double> fz(f.v.size());
      for (size_t i = 0; i < f.v.size(); ++i) fz[i] = f.v[i].z() - kZNearMm;
      clipByField(f.v, fz, -1e-12, clip3);
      f.v = clip3;
    }
    f.n = T.linear().col(2);
    f.origin = T * Vec3(0, 0, ls[l].z);  // a point of the template plane
    f.visible = !f.v.empty();
    if (!f.visible) continue;
    f.centroid = Vec3::Zero();
    for (const auto& v : f.v) f.centroid += v;
    f.centroid /= double(f.v.size());
    f.radius = 0, f.zmin = kInf, f.zmax = -kInf, f.kmax = 1;
    projectPinhole(f.v, f.w);
    f.box = Box();
    for (size_t i = 0; i < f.v.size(); ++i) {
      f.radius = std::max(f.radius, (f.v[i] - f.centroid).norm());
      f.zmin = std::min(f.zmin, f.v[i].z());
      f.zmax = std::max(f.zmax, f.v[i].z());
      f.kmax = std::max(f.kmax, std::sqrt(1 + f.w[i].squaredNorm()));
      f.box.add(f.w[i]);
    }
    double delta = dt + dw * ((f.centroid - t_palm).norm() + f.radius);
    for (int k : ls[l].path_joints)
      delta += dq[k] * ((f.centroid - pose->joint_origin_camera[k]).norm() + f.radius);
    f.delta_mm = delta;
    f.sat.build(f.w);
    f.box.grow(f.zmin - delta > kZNearMm ? f.kmax * delta / (f.zmin - delta) : 1e9);
    if (cfg.cull_outside_image && !f.box.meets(image_box)) f.visible = false;
  }
  for (size_t c = 0; c < chains.size(); ++c) {
    const ChainStatic& ch = chains[c];
    cf[c].normal = ch.normal_joint >= 0
                       ? pose->joint_axis_camera[ch.normal_joint].normalized()
                       : Vec3(pose->camera_T_link[ch.links.front()].linear().col(0));
    cf[c].own_done = false;
  }
}

void VisibilityAnalyzer::Impl::prepareAlong(const Vec3& nrm, const int* joints, int count,
                                            AlongTerms& t) const {
  t.w.resize(count);
  t.c.resize(count);
  t.d.resize(count);
  t.sum = t.spread = 0;
  t.o1 = count ? pose->joint_origin_camera[joints[0]] : Vec3::Zero();
  for (int i = 0; i < count; ++i) {
    const int k = joints[i];
    const Vec3& o = pose->joint_origin_camera[k];
    t.w[i] = nrm.cross(pose->joint_axis_camera[k]);
    t.c[i] = t.w[i].dot(o);
    t.d[i] = dq[k];
    t.sum += dq[k];
    t.spread = std::max(t.spread, (o - t.o1).norm());
  }
}

// How far the camera can move relative to the frame of link `c` (the fixed
// frame of a pair): palm motion about the wrist plus the joints down to c.
double VisibilityAnalyzer::Impl::sharedCameraMotion(int c) const {
  double mu = dt + dw * t_palm.norm();
  for (int k : ls[c].path_joints) mu += dq[k] * pose->joint_origin_camera[k].norm();
  return mu;
}

// Bound on how far the two templates' images can move relative to each other
// (normalised image units): their motion relative to the common ancestor's
// frame, that frame's rotation across the pair, and the parallax of its shared
// displacement.
double VisibilityAnalyzer::Impl::pairMargin(int a, int b) const {
  const LinkFrame& A = lf[a];
  const LinkFrame& B = lf[b];
  const int c = lca[static_cast<size_t>(a) * n + b];
  const auto& Jc = ls[c].path_joints;
  double rel = 0;
  for (size_t i = Jc.size(); i < ls[a].path_joints.size(); ++i) {
    const int k = ls[a].path_joints[i];
    rel += dq[k] * ((A.centroid - pose->joint_origin_camera[k]).norm() + A.radius);
  }
  for (size_t i = Jc.size(); i < ls[b].path_joints.size(); ++i) {
    const int k = ls[b].path_joints[i];
    rel += dq[k] * ((B.centroid - pose->joint_origin_camera[k]).norm() + B.radius);
  }
  double omega = dw, shared = dt + dw * ((A.centroid - t_palm).norm() + A.radius);
  for (int k : Jc) {
    omega += dq[k];
    shared += dq[k] * ((A.centroid - pose->joint_origin_camera[k]).norm() + A.radius);
  }
  const double D = (A.centroid - B.centroid).norm() + A.radius + B.radius;
  const double zmin = std::min(A.zmin, B.zmin), zmax = std::max(A.zmax, B.zmax);
  const double kk = std::max(A.kmax, B.kmax);
  Box u = A.box;
  u.add(Vec2(B.box.x0, B.box.y0));
  u.add(Vec2(B.box.x1, B.box.y1));
  const double moved = rel + omega * D;
  const double zeff = zmin - moved;
  if (zeff <= kZNearMm) return 1e9;
  return kk * moved / zeff + shared * (kk * (zmax - zmin) / (zmin * zmin) + u.diagonal() / zmin);
}

unsigned VisibilityAnalyzer::Impl::hingeRelation(int b) {
  const int a = model.links[b].parent, k = ls[b].hinge_joint;
  const Vec3 nj = pose->joint_axis_camera[k], oj = pose->joint_origin_camera[k];
  Vec3 da = nj.cross(lf[a].n), db = nj.cross(lf[b].n);
  if (da.norm() < 1e-9 || db.norm() < 1e-9 || oj.norm() < 1e-9) return 3;
  da.normalize(), db.normalize();
  if (da.dot(inside(a) - oj) < 0) da = -da;
  if (db.dot(inside(b) - oj) < 0) db = -db;
  // Does a template reach past the joint line, now or after its spins move?
  // The other joints of b spin A's outline (those before the hinge) or B's.
  const auto& jb = model.links[b].joints;
  const size_t hk = std::find(jb.begin(), jb.end(), k) - jb.begin();
  // Spins turn about a template normal, so they move its outline within its
  // plane: bound that by the full displacement.
  auto spinCrosses = [&](int link, const Vec3& dir, const int* spins, int count) {
    double sum = 0;
    for (int i = 0; i < count; ++i) sum += dq[spins[i]];
    for (const auto& v : lf[link].v)
      if (dir.dot(v - oj) - sum * (v - oj).norm() < -kContactMm) return true;
    return false;
  };
  const bool a_crosses = spinCrosses(a, da, jb.data(), static_cast<int>(hk));
  const bool b_crosses =
      spinCrosses(b, db, jb.data() + hk + 1, static_cast<int>(jb.size() - hk - 1));
  hinge_crosses[b] = a_crosses || b_crosses;
  const RevoluteView v = revoluteView(nj, oj, da, db);
  // The view direction in the joint frame moves with the camera relative to A.
  const double d_view = sharedCameraMotion(a) / oj.norm();
  return relationBits(revoluteRelation(v.theta_j - dq_lo[k], v.theta_j + dq_hi[k], v.theta_v,
                                       d_view, v.theta_n, d_view, cfg.phi_n_rad, a_crosses,
                                       b_crosses));
}

// Eq. 6 for links a, b of one path chain: the hinges between them must all
// satisfy Eq. 5's conditions, be parallel (a planar chain) and stay convex
// (turning one way, less than pi in total) over the motion interval.
unsigned VisibilityAnalyzer::Impl::withinChain(int a, int b, bool& applicable) const {
  applicable = false;
  const int ca = ls[a].chain;
  if (ca < 0 || ca != ls[b].chain || !chains[ca].is_path) return 3;
  const int anc = ls[a].depth < ls[b].depth ? a : b, desc = anc == a ? b : a;
  Vec3 n1 = Vec3::Zero();
  double sum_lo = 0, sum_hi = 0;
  bool all_pos = true, all_neg = true;
  unsigned p_down = 0, p_up = 0;  // anc >> desc possible, desc >> anc possible
  for (int m = desc; m != anc; m = model.links[m].parent) {
    if (m < 0 || ls[m].hinge_joint < 0 || hinge_crosses[m]) return 3;
    const int k = ls[m].hinge_joint, pm = model.links[m].parent;
    const Vec3 nj = pose->joint_axis_camera[k], oj = pose->joint_origin_camera[k];
    if (n1.isZero()) n1 = nj;
    if (nj.cross(n1).norm() > kAxisTolerance) return 3;
    const bool same_sense = nj.dot(n1) > 0;
    Vec3 da = nj.cross(lf[pm].n), db = nj.cross(lf[m].n);
    if (da.dot(inside(pm) - oj) < 0) da = -da;
    if (db.dot(inside(m) - oj) < 0) db = -db;
    const Vec3 ahead = -da;  // A's line continued through the joint
    const double tau = std::atan2(n1.dot(ahead.cross(db)), ahead.dot(db));
    const double lo = tau - (same_sense ? dq_lo[k] : dq_hi[k]),
                 hi = tau + (same_sense ? dq_hi[k] : dq_lo[k]);
    all_pos = all_pos && lo >= -1e-9;
    all_neg = all_neg && hi <= 1e-9;
    sum_hi += hi;
    sum_lo += lo;
    p_down |= hinge_bits[m] & 1u;
    p_up |= (hinge_bits[m] >> 1) & 1u;
  }
  const bool convex = (all_pos && sum_hi <= kPi) || (all_neg && -sum_lo <= kPi);
  if (!convex) return 3;
  applicable = true;
  const unsigned bits = p_down | (p_up << 1);  // relative to (anc, desc)
  return anc == a ? bits : swapBits(bits);
}

// The range of n.p over chain c's outlines, each point grown by its motion along
// n relative to the frame whose joints are the first `jstart` of its path.
SlabRange VisibilityAnalyzer::Impl::chainRange(int c, const Vec3& nrm, size_t jstart) {
  SlabRange r{kInf, -kInf};
  for (int l : chains[c].links) {
    const auto& pj = ls[l].path_joints;
    const int cnt = static_cast<int>(pj.size() - std::min(jstart, pj.size()));
    prepareAlong(nrm, pj.data() + (pj.size() - cnt), cnt, along);
    for (const auto& v : lf[l].v) {
      const double s = nrm.dot(v), m = along.eval(v);
      r.lo = std::min(r.lo, s - m), r.hi = std::max(r.hi, s + m);
    }
  }
  return r;
}

unsigned VisibilityAnalyzer::Impl::chainPairBits(int c1, int c2) {
  const int nc = static_cast<int>(chains.size());
  int16_t& cached = chain_pair[static_cast<size_t>(c1) * nc + c2];
  if (cached >= 0) return static_cast<unsigned>(cached);
  const int f1 = chains[c1].links.front(), f2 = chains[c2].links.front();
  const int c = lca[static_cast<size_t>(f1) * n + f2];
  unsigned bits = 3;
  ChainPairInfo info;
  info.chain_a = chains[c1].name;
  info.chain_b = chains[c2].name;
  if (ls[c].chain != c1 && ls[c].chain != c2) {
    const size_t jstart = ls[c].path_joints.size();
    // A chain's range along its own normal is the same for every partner whose
    // common ancestor is the root (all of them in a hand).
    auto ownRange = [&](int ci) {
      if (c != root) return chainRange(ci, cf[ci].normal, jstart);
      if (!cf[ci].own_done)
        cf[ci].own = chainRange(ci, cf[ci].normal, jstart), cf[ci].own_done = true;
      return cf[ci].own;
    };
    const double mu = sharedCameraMotion(c);
    const Vec3 n1 = cf[c1].normal, n2 = cf[c2].normal;
    const PlaneTestInput p1{ownRange(c1), chainRange(c2, n1, jstart), 0.0, mu};
    const PlaneTestInput p2{ownRange(c2), chainRange(c1, n2, jstart), 0.0, mu};
    const ChainPairResult r = chainPlanesRelation(p1, p2);
    bits = relationBits(r.relation);
    info.kase = r.kase;
    info.relation = r.relation;
    if (r.kase == ChainCase::BothCross) {
      // The report's Fig. 7 (d) line test, for the log: in the plane of the nearer chain.
      auto meanZ = [&](int ci) {
        double z = 0;
        for (int l : chains[ci].links) z += lf[l].centroid.z();
        return z / double(chains[ci].links.size());
      };
      const bool first_near = meanZ(c1) <= meanZ(c2);
      const int near_c = first_near ? c1 : c2, far_c = first_near ? c2 : c1;
      std::vector<Vec3> pts, line;
      for (int l : chains[near_c].links) pts.insert(pts.end(), lf[l].v.begin(), lf[l].v.end());
      for (int l : chains[far_c].links) line.push_back(pose->camera_T_link[l].translation());
      const int tip = chains[far_c].tip_link;
      line.push_back(pose->camera_T_link[tip] * Vec3(0, model.links[tip].length_mm, ls[tip].z));
      const Relation d = fig7dRule(cf[near_c].normal, pts, line);
      info.fig7d = first_near ? d : swapRelation(d);
    }
  }
  chain_info.push_back(info);
  cached = static_cast<int16_t>(bits);
  chain_pair[static_cast<size_t>(c2) * nc + c1] = static_cast<int16_t>(swapBits(bits));
  return bits;
}

// The palm's plane swept along the lines of sight: a chain wholly in front of
// it occludes the palm, a chain wholly behind it (its tip in the swept volume
// when they overlap) is occluded by it. Bits relative to (root, chain).
unsigned VisibilityAnalyzer::Impl::palmChainBits(int c) {
  int16_t& cached = palm_chain[c];
  if (cached >= 0) return static_cast<unsigned>(cached);
  const LinkFrame& P = lf[root];
  const Vec3 n0 = P.n;
  const double s0 = n0.dot(P.origin), h = -s0;
  unsigned bits = 3;
  ChainPairInfo info;
  info.chain_a = model.links[root].chain;
  info.chain_b = chains[c].name;
  info.palm = true;
  if (std::abs(h) > sharedCameraMotion(root)) {
    const double sg = h > 0 ? 1 : -1;
    const size_t jstart = ls[root].path_joints.size();
    bool front = true, behind = true;
    for (int l : chains[c].links) {
      const auto& pj = ls[l].path_joints;
      const int cnt = static_cast<int>(pj.size() - jstart);
      prepareAlong(n0, pj.data() + jstart, cnt, along);
      for (const auto& v : lf[l].v) {
        const double d = sg * (n0.dot(v) - s0), m = along.eval(v);
        if (d - m < -kContactMm) front = false;
        if (d + m > kContactMm) behind = false;
      }
    }
    bits = front ? 2u : 3u;
    if (behind) bits &= 1u;
    const int tip = chains[c].tip_link;
    const Vec3 tp = pose->camera_T_link[tip] * Vec3(0, model.links[tip].length_mm, ls[tip].z);
    if (sg * (n0.dot(tp) - s0) < 0 && tp.z() > kZNearMm) {
      palm_hull2 = convexHull(P.w);
      info.tip_in_swept_volume = pointInConvex(palm_hull2, Vec2(tp.x() / tp.z(), tp.y() / tp.z()));
    }
  }
  info.relation = relationFromBits(bits);
  chain_info.push_back(info);
  cached = static_cast<int16_t>(bits);
  return bits;
}

// Bits (bit 0: ref >> tgt, bit 1: tgt >> ref) from ref's template plane: the
// part of tgt that may lie in front of it and overlaps ref's image may occlude
// ref, the part that may lie behind it may be occluded (Fig. 7 (d) at template
// level). 3 if the camera may cross ref's plane within the motion bound.
unsigned VisibilityAnalyzer::Impl::splitBits(int ref, int tgt, const int* path_ref, int nref,
                                             double mu_shared, double margin) {
  const LinkFrame& R = lf[ref];
  const LinkFrame& T = lf[tgt];
  const Vec3 nrm = R.n;
  const double s0 = nrm.dot(R.origin), h = -s0;
  prepareAlong(nrm, path_ref, nref, along);
  const double mu_c = mu_shared + along.eval(Vec3::Zero());
  if (std::abs(h) <= mu_c) return 3;
  const double sg = h > 0 ? 1 : -1;
  prepareAlong(nrm, path_all.data(), static_cast<int>(path_all.size()), along);
  const size_t m = T.v.size();
  f_near.resize(m);
  f_far.resize(m);
  bool any_near = false, any_far = false;
  for (size_t i = 0; i < m; ++i) {
    const double d = sg * (nrm.dot(T.v[i]) - s0), mo = along.eval(T.v[i]);
    f_near[i] = d + mo;
    f_far[i] = mo - d;
    any_near = any_near || f_near[i] > kContactMm;
    any_far = any_far || f_far[i] > kContactMm;
  }
  unsigned bits = 0;
  // Test one side's part of tgt against ref's image; the whole outline (the
  // common case) is already prepared.
  auto partOverlaps = [&](const std::vector<double>& f) {
    if (std::all_of(f.begin(), f.end(), [](double x) { return x > kContactMm; }))
      return satOverlap(R.w, R.sat, T.w, &T.sat, margin);
    clipByField(T.v, f, kContactMm, clip3);
    projectPinhole(clip3, clip2);
    return satOverlap(R.w, R.sat, clip2, nullptr, margin);
  };
  auto whole = [](const std::vector<double>& f) {
    return std::all_of(f.begin(), f.end(), [](double x) { return x > kContactMm; });
  };
  if (any_near && any_far && whole(f_near) &&
      whole(f_far))  // tgt may lie on either side everywhere
    return satOverlap(R.w, R.sat, T.w, &T.sat, margin) ? 3u : 0u;
  if (any_near && partOverlaps(f_near)) bits |= 2;
  if (any_far && partOverlaps(f_far)) bits |= 1;
  return bits;
}

unsigned VisibilityAnalyzer::Impl::templateBits(int a, int b, double margin) {
  const LinkFrame& A = lf[a];
  const LinkFrame& B = lf[b];
  const int c = lca[static_cast<size_t>(a) * n + b];
  const size_t jc = ls[c].path_joints.size();
  const auto& Ja = ls[a].path_joints;
  const auto& Jb = ls[b].path_joints;
  const int na = static_cast<int>(Ja.size() - jc), nb = static_cast<int>(Jb.size() - jc);
  const int* pa = Ja.data() + jc;
  const int* pb = Jb.data() + jc;
  path_all.assign(pa, pa + na);
  path_all.insert(path_all.end(), pb, pb + nb);
  const double mu_shared = sharedCameraMotion(c);
  // Decide with the plane seen more face-on first; if that cannot decide, also
  // with the other one and keep the outcomes both allow.
  auto faceOn = [](const LinkFrame& f) {
    return std::abs(f.n.dot(f.origin)) / std::max(1e-9, f.centroid.norm());
  };
  unsigned bits;
  if (faceOn(A) >= faceOn(B)) {
    bits = splitBits(a, b, pa, na, mu_shared, margin);
    if (bits == 3) bits &= swapBits(splitBits(b, a, pb, nb, mu_shared, margin));
  } else {
    bits = swapBits(splitBits(b, a, pb, nb, mu_shared, margin));
    if (bits == 3) bits &= splitBits(a, b, pa, na, mu_shared, margin);
  }
  return bits;
}

VisibilityOrder VisibilityAnalyzer::Impl::compute(const Camera& camera, const HandState& state,
                                                  const Eigen::VectorXd& velocity, const Pose* p,
                                                  const VisibilityOrder* previous) {
  beginFrame(camera, state, velocity, p);
  VisibilityOrder out;
  out.num_links = n;
  const size_t nn = static_cast<size_t>(n);
  out.relation.assign(nn * nn, 0);
  out.rule.assign(nn * nn, static_cast<uint8_t>(VisibilityRule::Extent));
  const bool kin = cfg.kinematic_rules;
  for (int b = 0; b < n; ++b)
    hinge_bits[b] = kin && ls[b].hinge_joint >= 0 ? static_cast<uint8_t>(hingeRelation(b)) : 3;
  const int nc = static_cast<int>(chains.size());
  chain_pair.assign(static_cast<size_t>(nc) * nc, -1);
  palm_chain.assign(nc, -1);
  chain_info.clear();

  for (int a = 0; a < n; ++a)
    for (int b = a + 1; b < n; ++b) {
      unsigned bits = 0;
      VisibilityRule rule = VisibilityRule::TemplatePlanes;
      double margin = 0;
      if (!lf[a].visible || !lf[b].visible) {
        rule = VisibilityRule::Culled;
      } else if (!lf[a].box.meets(lf[b].box)) {
        rule = VisibilityRule::Extent;  // Overlap-Extent: the motion images cannot meet
      } else {
        margin = pairMargin(a, b);
        bool decided = false;
        unsigned known = 3;  // outcomes a kinematic rule still allows
        if (kin) {
          const int ca = ls[a].chain, cb = ls[b].chain;
          if (model.links[b].parent == a && ls[b].hinge_joint >= 0) {
            bits = hinge_bits[b], rule = VisibilityRule::Revolute, decided = true;
          } else if (model.links[a].parent == b && ls[a].hinge_joint >= 0) {
            bits = swapBits(hinge_bits[a]), rule = VisibilityRule::Revolute, decided = true;
          } else if (ca >= 0 && ca == cb) {
            bool applicable = false;
            known = withinChain(a, b, applicable);
            if (applicable && known != 3)
              bits = known, rule = VisibilityRule::WithinChain, decided = true;
          } else if (ca >= 0 && cb >= 0) {
            known = chainPairBits(ca, cb);
            if (known != 3) bits = known, rule = VisibilityRule::ChainPlanes, decided = true;
          } else if (a == root && cb >= 0) {
            known = palmChainBits(cb);
            if (known != 3) bits = known, rule = VisibilityRule::PalmVolume, decided = true;
          } else if (b == root && ca >= 0) {
            known = swapBits(palmChainBits(ca));
            if (known != 3) bits = known, rule = VisibilityRule::PalmVolume, decided = true;
          }
        }
        if (!decided) {
          // The template test only reports outcomes where the images meet.
          bits = templateBits(a, b, margin) & known, rule = VisibilityRule::TemplatePlanes;
        } else if (bits != 0 && rule != VisibilityRule::Revolute &&
                   !satOverlap(lf[a].w, lf[a].sat, lf[b].w, &lf[b].sat, margin)) {
          // Overlap-Extent on the outlines themselves (joint neighbours always touch).
          bits = 0, rule = VisibilityRule::Extent;
        }
      }
      out.relation[a * nn + b] = static_cast<uint8_t>(bits);
      out.relation[b * nn + a] = static_cast<uint8_t>(swapBits(bits));
      out.rule[a * nn + b] = out.rule[b * nn + a] = static_cast<uint8_t>(rule);
      const Relation r = relationFromBits(bits);
      if (r == Relation::AOccludesB)
        out.edges.push_back({a, b, rule});
      else if (r == Relation::BOccludesA)
        out.edges.push_back({b, a, rule});
      else if (r == Relation::Ambiguous)
        out.ambiguities.push_back({a, b, rule});
    }

  // Roots and neighbours are visited far to near (the last root visited ends
  // up first), or in last frame's order reversed so that free pairs keep it.
  std::vector<int> visit(n);
  bool from_prev =
      previous && previous->num_links == n && static_cast<int>(previous->order.size()) == n;
  if (from_prev) {
    std::vector<bool> seen(n, false);
    for (int l : previous->order) {
      if (l < 0 || l >= n || seen[l])
        from_prev = false;
      else
        seen[l] = true;
    }
  }
  if (from_prev) {
    visit.assign(previous->order.rbegin(), previous->order.rend());
  } else {
    // Fingers by the depth of their anchor points along the optical axis
    // (Sec. 3.3), the links of a chain by their own depth.
    std::vector<double> key(n), own(n);
    for (int l = 0; l < n; ++l) {
      own[l] = lf[l].visible ? lf[l].centroid.z() : pose->camera_T_link[l].translation().z();
      key[l] = ls[l].chain >= 0
                   ? pose->camera_T_link[chains[ls[l].chain].links.front()].translation().z()
                   : own[l];
    }
    std::iota(visit.begin(), visit.end(), 0);
    std::stable_sort(visit.begin(), visit.end(), [&](int x, int y) {
      if (key[x] != key[y]) return key[x] > key[y];
      return own[x] > own[y];
    });
  }
  out.cycles = occlusionCycles(n, out.edges);
  std::vector<uint8_t> use(nn * nn, 0);
  for (const auto& e : out.edges) use[static_cast<size_t>(e.occluder) * nn + e.occluded] = 1;
  if (!out.cycles.empty()) {
    // No order holds over the whole motion interval: keep the edges of pairs
    // that overlap at this state (an order for the current frame, if any).
    std::vector<OcclusionEdge> now;
    for (const auto& e : out.edges) {
      if (satOverlap(lf[e.occluder].w, lf[e.occluder].sat, lf[e.occluded].w, &lf[e.occluded].sat,
                     0))
        now.push_back(e);
      else
        use[static_cast<size_t>(e.occluder) * nn + e.occluded] = 0;
    }
    out.current_cycles = occlusionCycles(n, now);
  }
  out.order =
      dfsOrder(n, visit, [&](int u, int v) { return use[static_cast<size_t>(u) * nn + v] != 0; });
  const double px = std::sqrt(std::max(0.0, camera.fx * camera.fy));
  for (auto& amb : out.ambiguities)
    amb.overlap_px = convexIntersectionArea(lf[amb.a].w, lf[amb.b].w) * px * px;
  out.chains = chain_info;
  return out;
}

// ---------------------------------------------------------------------------
// Public wrappers

VisibilityAnalyzer::VisibilityAnalyzer(const HandModel& model, const VisibilityConfig& config)
    : impl_(std::make_unique<Impl>()) {
  auto bad = [&](const char* field, double v) {
    if (!(v >= 0) || !std::isfinite(v))
      throw InputError(std::string("visibility config: ") + field +
                       " must be a finite number >= 0, got " + std::to_string(v));
  };
  bad("joint_bound_rad", config.joint_bound_rad);
  bad("palm_rotation_bound_rad", config.palm_rotation_bound_rad);
  bad("palm_translation_bound_mm", config.palm_translation_bound_mm);
  bad("velocity_gain", config.velocity_gain);
  bad("phi_n_rad", config.phi_n_rad);
  impl_->model = model;
  impl_->cfg = config;
  impl_->build();
}

VisibilityAnalyzer::~VisibilityAnalyzer() = default;
VisibilityAnalyzer::VisibilityAnalyzer(VisibilityAnalyzer&&) noexcept = default;
VisibilityAnalyzer& VisibilityAnalyzer::operator=(VisibilityAnalyzer&&) noexcept = default;

VisibilityOrder VisibilityAnalyzer::compute(const Camera& camera, const HandState& state,
                                            const Eigen::VectorXd& velocity, const Pose* pose,
                                            const VisibilityOrder* previous) {
  return impl_->compute(camera, state, velocity, pose, previous);
}

const HandModel& VisibilityAnalyzer::model() const { return impl_->model; }
const VisibilityConfig& VisibilityAnalyzer::config() const { return impl_->cfg; }
bool VisibilityAnalyzer::revoluteApplies(int link) const {
  return link >= 0 && link < impl_->n && impl_->ls[link].hinge_joint >= 0;
}

VisibilityOrder computeVisibility(const HandModel& model, const Camera& camera,
                                  const HandState& state, const Eigen::VectorXd& velocity,
                                  const VisibilityConfig& config) {
  VisibilityAnalyzer a(model, config);
  return a.compute(camera, state, velocity);
}

VisibilitySequence::VisibilitySequence(const HandModel& model, const VisibilityConfig& config)
    : analyzer_(model, config) {}

const VisibilityOrder& VisibilitySequence::update(const Camera& camera, const HandState& state,
                                                  const Eigen::VectorXd& velocity,
                                                  const Pose* pose) {
  VisibilityOrder next =
      analyzer_.compute(camera, state, velocity, pose, have_ ? &current_ : nullptr);
  event_ = have_ ? occlusionEvent(analyzer_.model(), current_, next) : OcclusionEvent{};
  current_ = std::move(next);
  have_ = true;
  return current_;
}

void VisibilitySequence::choose(const std::vector<int>& order) {
  const int n = current_.num_links;
  std::vector<bool> seen(n, false);
  bool ok = have_ && static_cast<int>(order.size()) == n;
  for (int l : order) {
    if (!ok || l < 0 || l >= n || seen[l]) {
      ok = false;
      break;
    }
    seen[l] = true;
  }
  if (!ok)
    throw InputError("visibility: chosen order is not a permutation of the " + std::to_string(n) +
                     " links of the last update");
  current_.order = order;
}

void VisibilitySequence::reset() {
  have_ = false;
  current_ = VisibilityOrder{};
  event_ = OcclusionEvent{};
}

std::function<std::vector<int>(const HandModel&, const Camera&, const HandState&,
                               const Eigen::VectorXd&)>
makeVisibilityOrderFn(const HandModel& model, const VisibilityConfig& config) {
  auto seq = std::make_shared<VisibilitySequence>(model, config);
  return [seq, config](const HandModel& m, const Camera& c, const HandState& s,
                       const Eigen::VectorXd& v) {
    if (m.links.size() != seq->model().links.size() ||
        m.joints.size() != seq->model().joints.size() || m.name != seq->model().name)
      *seq = VisibilitySequence(m, config);
    return seq->update(c, s, v).order;
  };
}

}  // namespace digiteyes
