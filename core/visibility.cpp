#include "core/visibility.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <sstream>

#include "core/error.hpp"

namespace digiteyes {

namespace {

constexpr double kPi = M_PI;
constexpr double kTwoPi = 2 * M_PI;
constexpr double kZNearMm = 1.0;          // templates are clipped to z >= this before projecting
constexpr double kHingeToleranceMm = 1.0;  // a template may poke this far past its hinge line
constexpr double kAxisTolerance = 1e-6;    // |cos| / |sin| for "in the plane" / "parallel"
constexpr double kContactMm = 1e-6;        // points this close to a plane touch it
constexpr double kInf = std::numeric_limits<double>::infinity();

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;

double wrapPi(double a) {
  a = std::fmod(a + kPi, kTwoPi);
  if (a < 0) a += kTwoPi;
  return a - kPi;
}

// Does [lo, hi] (any reals) meet [r0, r1] modulo 2 pi?
bool meetsModulo(double lo, double hi, double r0, double r1) {
  if (r1 < r0 || hi < lo) return false;
  if (hi - lo >= kTwoPi) return true;
  const double shift = std::floor((lo - r1) / kTwoPi);
  for (int k = 0; k < 4; ++k) {
    double s = (-shift - 1 + k) * kTwoPi;
    if (lo + s <= r1 && hi + s >= r0) return true;
  }
  return false;
}

double cross2(const Vec2& o, const Vec2& a, const Vec2& b) {
  return (a - o).x() * (b - o).y() - (a - o).y() * (b - o).x();
}

// Andrew's monotone chain; counter-clockwise, no repeated points.
std::vector<Vec2> convexHull(std::vector<Vec2> p) {
  std::sort(p.begin(), p.end(), [](const Vec2& a, const Vec2& b) {
    return a.x() < b.x() || (a.x() == b.x() && a.y() < b.y());
  });
  p.erase(std::unique(p.begin(), p.end(), [](const Vec2& a, const Vec2& b) { return (a - b).norm() < 1e-12; }),
          p.end());
  if (p.size() < 3) return p;
  std::vector<Vec2> h(2 * p.size());
  size_t k = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    while (k >= 2 && cross2(h[k - 2], h[k - 1], p[i]) <= 0) --k;
    h[k++] = p[i];
  }
  for (size_t i = p.size() - 1, t = k + 1; i > 0; --i) {
    while (k >= t && cross2(h[k - 2], h[k - 1], p[i - 1]) <= 0) --k;
    h[k++] = p[i - 1];
  }
  h.resize(k - 1);
  return h;
}

bool pointInConvex(const std::vector<Vec2>& poly, const Vec2& q) {
  if (poly.size() < 3) return false;
  double sign = 0;
  for (size_t i = 0; i < poly.size(); ++i) {
    double c = cross2(poly[i], poly[(i + 1) % poly.size()], q);
    if (c == 0) continue;
    if (sign == 0) sign = c;
    else if ((c > 0) != (sign > 0)) return false;
  }
  return true;
}

bool segmentsIntersect(const Vec2& a, const Vec2& b, const Vec2& c, const Vec2& d) {
  double d1 = cross2(c, d, a), d2 = cross2(c, d, b), d3 = cross2(a, b, c), d4 = cross2(a, b, d);
  return ((d1 > 0) != (d2 > 0)) && ((d3 > 0) != (d4 > 0));
}

struct Box {
  double x0 = kInf, y0 = kInf, x1 = -kInf, y1 = -kInf;
  void add(const Vec2& p) {
    x0 = std::min(x0, p.x()), y0 = std::min(y0, p.y());
    x1 = std::max(x1, p.x()), y1 = std::max(y1, p.y());
  }
  void grow(double g) { x0 -= g, y0 -= g, x1 += g, y1 += g; }
  bool meets(const Box& o) const { return x0 <= o.x1 && o.x0 <= x1 && y0 <= o.y1 && o.y0 <= y1; }
  double diagonal() const { return std::hypot(x1 - x0, y1 - y0); }
};

// Separating-axis test of two convex polygons (any orientation, any vertex
// count >= 1); they "overlap" unless some axis separates them by more than
// `margin`. Conservative near corners, which is the safe side here.
bool convexOverlap(const std::vector<Vec2>& a, const std::vector<Vec2>& b, double margin) {
  if (a.empty() || b.empty()) return false;
  auto separated = [&](const Vec2& axis_in) {
    double len = axis_in.norm();
    if (len < 1e-15) return false;
    Vec2 axis = axis_in / len;
    double amin = kInf, amax = -kInf, bmin = kInf, bmax = -kInf;
    for (const auto& p : a) {
      double s = axis.dot(p);
      amin = std::min(amin, s), amax = std::max(amax, s);
    }
    for (const auto& p : b) {
      double s = axis.dot(p);
      bmin = std::min(bmin, s), bmax = std::max(bmax, s);
    }
    return amax + margin < bmin || bmax + margin < amin;
  };
  if (separated(Vec2(1, 0)) || separated(Vec2(0, 1))) return false;
  for (const auto* poly : {&a, &b}) {
    const size_t m = poly->size();
    if (m < 2) continue;
    for (size_t i = 0; i < m; ++i) {
      Vec2 e = (*poly)[(i + 1) % m] - (*poly)[i];
      if (separated(Vec2(-e.y(), e.x()))) return false;
    }
  }
  return true;
}

// Sutherland-Hodgman against one "plane" given as a value per vertex: keeps the
// part with f > eps, interpolating f linearly along the edges.
void clipByField(const std::vector<Vec3>& in, const std::vector<double>& f, double eps, std::vector<Vec3>& out) {
  out.clear();
  const size_t m = in.size();
  if (m == 0) return;
  if (m == 1) {
    if (f[0] > eps) out.push_back(in[0]);
    return;
  }
  for (size_t i = 0; i < m; ++i) {
    size_t j = (i + 1) % m;
    bool ini = f[i] > eps, inj = f[j] > eps;
    if (ini) out.push_back(in[i]);
    if (ini != inj) {
      double t = (eps - f[i]) / (f[j] - f[i]);
      out.push_back(in[i] + t * (in[j] - in[i]));
    }
  }
}

void project(const std::vector<Vec3>& in, std::vector<Vec2>& out) {
  out.resize(in.size());
  for (size_t i = 0; i < in.size(); ++i) out[i] = Vec2(in[i].x() / in[i].z(), in[i].y() / in[i].z());
}

unsigned swapBits(unsigned b) { return ((b & 1u) << 1) | ((b & 2u) >> 1); }

}  // namespace

// ---------------------------------------------------------------------------
// Names

Relation swapRelation(Relation r) { return relationFromBits(swapBits(relationBits(r))); }

const char* relationName(Relation r) {
  switch (r) {
    case Relation::Disjoint: return "disjoint";
    case Relation::AOccludesB: return "A>>B";
    case Relation::BOccludesA: return "B>>A";
    case Relation::Ambiguous: return "ambiguous";
  }
  return "?";
}

const char* ruleName(VisibilityRule r) {
  switch (r) {
    case VisibilityRule::Extent: return "extent";
    case VisibilityRule::Revolute: return "revolute (Eq. 5)";
    case VisibilityRule::WithinChain: return "within chain (Eq. 6)";
    case VisibilityRule::ChainPlanes: return "chain planes (Fig. 7a/b)";
    case VisibilityRule::PalmVolume: return "palm volume";
    case VisibilityRule::TemplatePlanes: return "template planes (App. A, Fig. 7c/d)";
    case VisibilityRule::Culled: return "culled";
  }
  return "?";
}

const char* chainCaseName(ChainCase c) {
  switch (c) {
    case ChainCase::SeparatedBoth: return "a";
    case ChainCase::OneCrosses: return "b";
    case ChainCase::BothCross: return "c";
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

Relation revoluteRelation(double theta_j_lo, double theta_j_hi, double theta_v0, double d_v, double theta_n0,
                          double d_n, double phi_n) {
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
      double a = lo + k * kTwoPi, b = hi + k * kTwoPi;
      double p0 = std::max(a, 0.0), p1 = std::min(b, kPi);
      if (p0 <= p1) pos_min = std::min(pos_min, p0), pos_max = std::max(pos_max, p1);
      double n0 = std::max(a, -kPi), n1 = std::min(b, 0.0);
      if (n0 <= n1) neg_min = std::min(neg_min, n0), neg_max = std::max(neg_max, n1);
    }
  }
  unsigned bits = 0;
  // theta_v > 0: I_j meets [0, theta_v + d_v] => B >> A; [theta_v - d_v - pi, 0] => A >> B.
  if (pos_max >= pos_min) {
    if (meetsModulo(theta_j_lo, theta_j_hi, 0, pos_max)) bits |= 2;
    if (meetsModulo(theta_j_lo, theta_j_hi, pos_min - kPi, 0)) bits |= 1;
  }
  // theta_v < 0: I_j meets [theta_v - d_v, 0] => B >> A; [0, theta_v + d_v + pi] => A >> B.
  if (neg_max >= neg_min) {
    if (meetsModulo(theta_j_lo, theta_j_hi, neg_min, 0)) bits |= 2;
    if (meetsModulo(theta_j_lo, theta_j_hi, 0, neg_max + kPi)) bits |= 1;
  }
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
    if (cam_lo > p.own.hi) allowed &= 2u;   // camera on the other's side of a separating plane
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
  r.kase = s1 && s2 ? ChainCase::SeparatedBoth : (s1 || s2 ? ChainCase::OneCrosses : ChainCase::BothCross);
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
  if (a < 0 || b < 0 || a >= n || b >= n || a == b || static_cast<int>(v.order.size()) != n) return std::nullopt;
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

OcclusionEvent occlusionEvent(const HandModel& model, const VisibilityOrder& prev, const VisibilityOrder& cur) {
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
        auto edgeOf = [](Relation r, int u, int w, VisibilityRule rule, std::vector<OcclusionEdge>& to) {
          if (r == Relation::AOccludesB) to.push_back({u, w, rule});
          if (r == Relation::BOccludesA) to.push_back({w, u, rule});
        };
        if (rp == Relation::AOccludesB || rp == Relation::BOccludesA) {
          if (rc != rp) edgeOf(rp, x, y, prev.ruleOf(x, y), ev.edges_removed);
        }
        if (rc == Relation::AOccludesB || rc == Relation::BOccludesA) edgeOf(rc, x, y, cur.ruleOf(x, y), ev.edges_added);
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
    if (r == Relation::AOccludesB) why = " (" + name(x) + " will-occlude " + name(y) + ", " + ruleName(cur.ruleOf(x, y)) + ")";
    else if (r == Relation::Ambiguous) why = " (ambiguous)";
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

struct LinkStatic {
  std::vector<Vec2> hull;        // convex hull of the template boundary (u, v), CCW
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
  std::vector<Vec3> v;  // hull, camera frame, clipped to z >= kZNearMm
  std::vector<Vec2> w;  // normalised image coordinates of v
  Vec3 n = Vec3::UnitZ(), origin = Vec3::Zero(), centroid = Vec3::Zero();
  double radius = 0, zmin = 0, zmax = 0, kmax = 1;
  double delta_mm = 0;  // bound on the displacement of any template point
  Box box;              // image extent of the motion image (normalised)
  bool visible = false;
};

struct ChainFrame {
  bool pair_done = false;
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
  std::vector<double> dq;  // per joint motion bound, rad
  std::vector<double> dq_lo, dq_hi;  // the clamped interval: [q - dq_lo, q + dq_hi]
  double dw = 0, dt = 0;   // palm rotation (rad) and translation (mm) bounds
  Vec3 t_palm = Vec3::Zero();
  std::vector<LinkFrame> lf;
  std::vector<uint8_t> hinge_bits;                 // per link: Eq. 5 bits (parent = A)
  std::vector<int16_t> chain_pair;                 // nc x nc: bits, -1 = not computed
  std::vector<int16_t> palm_chain;                 // per chain: bits, -1 = not computed
  std::vector<ChainPairInfo> chain_info;
  // Cached image box of the camera.
  Camera cached_cam;
  bool have_cam = false;
  Box image_box;
  // Scratch.
  std::vector<double> f_near, f_far;
  std::vector<Vec3> clip3;
  std::vector<Vec2> clip2;

  void build();
  void checkHinges();
  void beginFrame(const Camera& camera, const HandState& state, const Eigen::VectorXd& velocity, const Pose* p);
  double jointDelta(int k) const { return dq[k]; }
  // Motion of point p along n caused by `count` joints starting at `joints`.
  double motionAlong(const Vec3& nrm, const Vec3& p, const int* joints, int count) const;
  double sharedCameraMotion(int lca_link) const;
  unsigned hingeRelation(int child) const;
  unsigned withinChain(int a, int b, bool& applicable) const;
  unsigned chainPairBits(int c1, int c2);
  unsigned palmChainBits(int c);
  unsigned templateBits(int a, int b);
  unsigned splitBits(int ref, int tgt, const int* path_ref, int nref, const std::vector<int>& path_all,
                     double mu_shared, double margin);
  VisibilityOrder compute(const Camera& camera, const HandState& state, const Eigen::VectorXd& velocity,
                          const Pose* p, const VisibilityOrder* previous);
};

void VisibilityAnalyzer::Impl::build() {
  n = static_cast<int>(model.links.size());
  if (n == 0) throw InputError(model.source + ": model has no links");
  ls.assign(n, {});
  for (int i = 0; i < n; ++i) {
    const Link& l = model.links[i];
    if (l.parent < 0) root = i;
    ls[i].hull = convexHull(l.boundary);
    if (ls[i].hull.empty()) throw InputError(model.source + ": link '" + l.name + "': empty template boundary");
    if (l.parent >= 0) {
      ls[i].path_joints = ls[l.parent].path_joints;
      ls[i].depth = ls[l.parent].depth + 1;
    }
    for (int j : l.joints) ls[i].path_joints.push_back(j);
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
    auto it = std::find_if(chains.begin(), chains.end(), [&](const ChainStatic& c) { return c.name == name; });
    if (it == chains.end()) {
      chains.push_back({name, {}, false, -1, -1});
      it = chains.end() - 1;
    }
    it->links.push_back(i);
    ls[i].chain = static_cast<int>(it - chains.begin());
  }
  // Rest pose for the static checks.
  HandState rest = HandState::rest(model);
  Pose p = forwardKinematics(model, rest);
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
  checkHinges();
  lf.assign(n, {});
  hinge_bits.assign(n, 0);
  dq.assign(model.joints.size(), 0);
  dq_lo.assign(model.joints.size(), 0);
  dq_hi.assign(model.joints.size(), 0);
}

// Eq. 5 needs a hinge whose axis lies in both template planes, a parent
// template behind the hinge line and a child template in front of it. Other
// joints of the child may only spin a template in its own plane. Checked at the
// limits of those spins, with a tolerance for rounded template corners.
void VisibilityAnalyzer::Impl::checkHinges() {
  const HandState rest = HandState::rest(model);
  for (int b = 0; b < n; ++b) {
    const Link& lb = model.links[b];
    if (lb.parent < 0 || lb.joints.empty()) continue;
    const int a = lb.parent;
    for (size_t hk = 0; hk < lb.joints.size(); ++hk) {
      const int k = lb.joints[hk];
      // Samples: rest, and every combination of the other joints of b at their limits.
      std::vector<int> others;
      for (int j : lb.joints)
        if (j != k) others.push_back(j);
      const int combos = 1 << std::min<int>(static_cast<int>(others.size()), 4);
      bool ok = true;
      for (int c = -1; c < combos && ok; ++c) {
        HandState s = rest;
        if (c >= 0)
          for (size_t o = 0; o < others.size() && o < 4; ++o) {
            const Joint& jo = model.joints[others[o]];
            s.joints_rad[others[o]] = (c >> o) & 1 ? jo.max_rad : jo.min_rad;
          }
        for (double qk : {model.joints[k].min_rad, model.joints[k].rest_rad, model.joints[k].max_rad}) {
          s.joints_rad[k] = qk;
          const Pose p = forwardKinematics(model, s);
          const Vec3 nj = p.joint_axis_camera[k], oj = p.joint_origin_camera[k];
          const Vec3 na = p.camera_T_link[a].linear().col(2), nb = p.camera_T_link[b].linear().col(2);
          if (std::abs(nj.dot(na)) > kAxisTolerance || std::abs(nj.dot(nb)) > kAxisTolerance ||
              std::abs(na.dot(oj - p.camera_T_link[a].translation())) > kAxisTolerance * 1e3) {
            ok = false;
            break;
          }
          for (int o : others) {
            const Vec3 ax = p.joint_axis_camera[o];
            const bool before = std::find(lb.joints.begin(), lb.joints.end(), o) - lb.joints.begin() <
                                static_cast<long>(hk);
            const Vec3 want = before ? na : nb;
            if (ax.cross(want).norm() > kAxisTolerance) ok = false;
          }
          if (!ok) break;
          auto side = [&](int link, const Vec3& nl) {
            Vec3 d = nj.cross(nl).normalized();
            const Eigen::Isometry3d& T = p.camera_T_link[link];
            Vec3 c3 = Vec3::Zero();
            for (const auto& h : ls[link].hull) c3 += T * Vec3(h.x(), h.y(), 0);
            c3 /= double(ls[link].hull.size());
            if (d.dot(c3 - oj) < 0) d = -d;
            for (const auto& h : ls[link].hull)
              if (d.dot(T * Vec3(h.x(), h.y(), 0) - oj) < -kHingeToleranceMm) return false;
            return true;
          };
          if (!side(a, na) || !side(b, nb)) {
            ok = false;
            break;
          }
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
    throw InputError("visibility: velocity has " + std::to_string(velocity.size()) + " entries, the model '" +
                     model.name + "' has " + std::to_string(nd) + " DOFs");
  if (!state.allFinite() || (velocity.size() && !velocity.allFinite()))
    throw InputError("visibility: state or velocity is not finite");
  if (state.joints_rad.size() != static_cast<int>(model.joints.size()))
    throw InputError("visibility: state has " + std::to_string(state.joints_rad.size()) + " joint angles, model '" +
                     model.name + "' has " + std::to_string(model.joints.size()));
  const double g = cfg.velocity_gain;
  auto vel = [&](int i) { return velocity.size() ? std::abs(velocity[i]) : 0.0; };
  dw = dt = 0;
  if (model.palm_rotation_free) {
    const int o = model.rotationOffset();
    dw = cfg.palm_rotation_bound_rad +
         g * (velocity.size() ? velocity.segment<3>(o).norm() : 0.0);
  }
  if (model.palm_translation_free) {
    const int o = model.translationOffset();
    dt = cfg.palm_translation_bound_mm + g * (velocity.size() ? velocity.segment<3>(o).norm() : 0.0);
  }
  for (size_t k = 0; k < model.joints.size(); ++k) {
    const Joint& j = model.joints[k];
    const double d = cfg.joint_bound_rad + g * vel(model.jointOffset() + static_cast<int>(k));
    const double q = state.joints_rad[k];
    // Clamp the interval to the limits (the solver clamps the state to them).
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
  if (static_cast<int>(pose->camera_T_link.size()) != n) throw InputError("visibility: pose does not match the model");
  t_palm = pose->camera_T_link[root].translation();

  if (cfg.cull_outside_image) {
    const bool same = have_cam && cached_cam.fx == camera.fx && cached_cam.fy == camera.fy &&
                      cached_cam.cx == camera.cx && cached_cam.cy == camera.cy && cached_cam.k1 == camera.k1 &&
                      cached_cam.k2 == camera.k2 && cached_cam.p1 == camera.p1 && cached_cam.p2 == camera.p2 &&
                      cached_cam.k3 == camera.k3 && cached_cam.width == camera.width &&
                      cached_cam.height == camera.height;
    if (!same) {
      image_box = Box();
      const double W = camera.width, H = camera.height;
      for (double x : {0.0, W / 2, W})
        for (double y : {0.0, H / 2, H}) {
          Vec3 r = camera.unproject(Vec2(x - 0.5, y - 0.5));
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
    for (const auto& h : ls[l].hull) {
      f.v.push_back(T * Vec3(h.x(), h.y(), 0));
      behind = behind || f.v.back().z() < kZNearMm;
    }
    if (behind) {
      std::vector<double> fz(f.v.size());
      for (size_t i = 0; i < f.v.size(); ++i) fz[i] = f.v[i].z() - kZNearMm;
      std::vector<Vec3> kept;
      clipByField(f.v, fz, -1e-12, kept);
      f.v = kept;
    }
    f.n = T.linear().col(2);
    f.origin = T.translation();
    f.visible = !f.v.empty();
    if (!f.visible) continue;
    f.centroid = Vec3::Zero();
    for (const auto& v : f.v) f.centroid += v;
    f.centroid /= double(f.v.size());
    f.radius = 0, f.zmin = kInf, f.zmax = -kInf, f.kmax = 1;
    project(f.v, f.w);
    f.box = Box();
    for (size_t i = 0; i < f.v.size(); ++i) {
      f.radius = std::max(f.radius, (f.v[i] - f.centroid).norm());
      f.zmin = std::min(f.zmin, f.v[i].z());
      f.zmax = std::max(f.zmax, f.v[i].z());
      f.kmax = std::max(f.kmax, std::sqrt(1 + f.w[i].squaredNorm()));
      f.box.add(f.w[i]);
    }
    double delta = dt + dw * ((f.centroid - t_palm).norm() + f.radius);
    for (int k : ls[l].path_joints) delta += dq[k] * ((f.centroid - pose->joint_origin_camera[k]).norm() + f.radius);
    f.delta_mm = delta;
    const double growth = f.zmin - delta > kZNearMm ? f.kmax * delta / (f.zmin - delta) : 1e9;
    f.box.grow(growth);
    if (cfg.cull_outside_image && !f.box.meets(image_box)) f.visible = false;
  }
}

double VisibilityAnalyzer::Impl::motionAlong(const Vec3& nrm, const Vec3& p, const int* joints, int count) const {
  double first = 0, sum = 0, lever = 0;
  for (int i = 0; i < count; ++i) {
    const int k = joints[i];
    const Vec3 r = p - pose->joint_origin_camera[k];
    first += dq[k] * std::abs(nrm.dot(pose->joint_axis_camera[k].cross(r)));
    sum += dq[k];
    lever = std::max(lever, r.norm());
  }
  // First order per joint, plus a bound on the second-order terms of the composition.
  return first + 0.5 * sum * sum * lever;
}

// How far the camera can move relative to the frame of link `c` (the fixed
// frame of a pair): palm motion about the wrist plus the joints down to c.
double VisibilityAnalyzer::Impl::sharedCameraMotion(int c) const {
  double mu = dt + dw * t_palm.norm();
  for (int k : ls[c].path_joints) mu += dq[k] * pose->joint_origin_camera[k].norm();
  return mu;
}

