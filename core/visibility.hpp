// Visibility ordering of the link templates from the kinematics (method.md §6;
// report Sec. 2.2, 3, 4 and App. A): will-occlude relations between links under
// a per-frame motion bound, the occlusion graph, its depth-first topological
// sort (most visible first: no template is occluded by one after it), cycles,
// occlusion ambiguities, alternative orders for an ambiguous pair, and occlusion
// events between frames. docs/visibility.md explains the cases.
//
// Threads: VisibilityAnalyzer keeps per-frame scratch buffers, so one instance
// belongs to one thread (the tracker thread); the free functions and the
// relation primitives are pure and may be called from anywhere.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/camera.hpp"
#include "core/kinematics.hpp"
#include "core/model.hpp"
#include "core/state.hpp"

namespace digiteyes {

// A binary occlusion relation between bodies A and B over the motion interval
// (report Sec. 2.2). Stored as two "possible" bits: bit 0 = A may occlude B,
// bit 1 = B may occlude A. Both bits set is an occlusion ambiguity (Sec. 4.1).
enum class Relation : uint8_t {
  Disjoint = 0,    // A ~ B: the projections cannot overlap with either in front
  AOccludesB = 1,  // A >> B: A will-occlude B
  BOccludesA = 2,  // B >> A
  Ambiguous = 3,   // both outcomes possible under the motion bound
};
inline Relation relationFromBits(unsigned bits) { return static_cast<Relation>(bits & 3u); }
inline unsigned relationBits(Relation r) { return static_cast<unsigned>(r); }
// The same relation seen from B (A >> B becomes B >> A).
Relation swapRelation(Relation r);
const char* relationName(Relation r);  // "disjoint", "A>>B", "B>>A", "ambiguous"

// Which test decided a link pair (for logs, events and docs/visibility.md).
enum class VisibilityRule : uint8_t {
  Extent,          // App. A Overlap-Extent: the motion images' image extents do not meet
  Revolute,        // Eq. 5: the two links share a revolute joint
  WithinChain,     // Eq. 6: two links of one planar convex chain, from the joints between them
  ChainPlanes,     // Fig. 7 (a)/(b): the chains' planes (slabs) separate them
  PalmVolume,      // Sec. 3.3: the chain lies wholly in front of / behind the palm plane
  TemplatePlanes,  // App. A Will-Occlude for two planar templates (Fig. 7 (c)/(d) at link level)
  Culled,          // a link outside the image or behind the camera
};
const char* ruleName(VisibilityRule r);

// Per-frame motion bound. Each DOF may change by |velocity| * velocity_gain plus
// its bound between this frame and the next; intervals are clamped to the joint
// limits. Units: per frame.
struct VisibilityConfig {
  double joint_bound_rad = 0.03;
  double palm_rotation_bound_rad = 0.02;
  double palm_translation_bound_mm = 3.0;
  double velocity_gain = 1.0;
  // Eq. 5's threshold phi_n: if the view is more than phi_n out of a joint plane
  // the two links count as disjoint (the report's steep-finger-plane shortcut).
  // With finite template widths that is an approximation, so the default
  // (pi/2) switches it off and Eq. 4's quadrants alone decide.
  double phi_n_rad = 1.5707963267948966;
  // Eq. 5, Eq. 6 and the chain tests of Sec. 3.3; false = the general
  // template-pair test of App. A for every pair (any model, slower).
  bool kinematic_rules = true;
  // Links whose motion image lies outside the image are left out of the graph.
  bool cull_outside_image = true;
  // Per link (or empty = 0): where the tracker puts the template plane, as an
  // offset along the link's z axis in mm (Tracker's surface_offset moves them
  // onto the skin). Eq. 5 and Eq. 6 need templates whose planes contain their
  // joint lines, so pairs with a moved template use the general template test.
  std::vector<double> plane_z_mm;
};

// --- Eq. 4 / Eq. 5: two links sharing a revolute joint -----------------------
// Angles in the joint frame, report's conventions (docs/visibility.md): with the
// joint axis n_j as the positive sense of rotation, theta_j is the angle from
// link A's direction (from the joint into A, the fixed link nearer the base) to
// link B's direction, so +-pi is a straight joint and 0 is folded flat;
// theta_v is the angle from A's direction to the viewing vector E_v (the
// direction from the joint to the camera, projected into the joint plane);
// theta_n is the elevation of that direction out of the joint plane.
struct RevoluteView {
  double theta_j = 0, theta_v = 0, theta_n = 0;
};
RevoluteView revoluteView(const Eigen::Vector3d& joint_axis, const Eigen::Vector3d& joint_origin,
                          const Eigen::Vector3d& a_direction, const Eigen::Vector3d& b_direction,
                          const Eigen::Vector3d& camera_centre = Eigen::Vector3d::Zero());
// Eq. 5. I_j = [theta_j_lo, theta_j_hi] (may run past +-pi; taken modulo 2 pi),
// I_v = theta_v0 +- d_v, I_n = theta_n0 +- d_n. A is the fixed link. The report
// assumes each template lies on its own side of the joint line; a_crosses /
// b_crosses say that part of A's / B's template lies past it (the palm past a
// knuckle, a spun thumb phalanx): those parts lie in the half-planes -A / -B,
// which are ordered in the quadrants Eq. 5 calls disjoint (docs/visibility.md).
Relation revoluteRelation(double theta_j_lo, double theta_j_hi, double theta_v0, double d_v,
                          double theta_n0, double d_n, double phi_n, bool a_crosses = false,
                          bool b_crosses = false);

// --- Eq. 6: links 1 and 3 of a planar convex chain ---------------------------
// From the two joint relations r12 (1 vs 2) and r23 (2 vs 3), the relation of 1
// vs 3: 1>>2 or 2>>3 => 1>>3; 2>>1 or 3>>2 => 3>>1; both disjoint => disjoint;
// when the two rows both fire the result is Ambiguous (the caller then uses the
// template test). Generalises to longer chains by OR-ing the joints between.
Relation withinChainRelation(Relation r12, Relation r23);

// --- Fig. 7: two chains ------------------------------------------------------
// Each chain is a slab of points about its own plane. For chain 1's plane
// normal n1 the caller gives the range of n1.p over chain 1 and over chain 2,
// each grown by the points' motion along n1, and the camera's coordinate n1.c
// with its motion bound; same for n2. A range that stays clear of the other
// chain's slab is a chain that does not cross the dividing line (bounded
// distance, Sec. 3.3).
struct SlabRange {
  double lo = 0, hi = 0;
};
struct PlaneTestInput {
  SlabRange own;      // the plane's chain along its normal
  SlabRange other;    // the other chain along the same normal
  double camera = 0;  // n.c
  double camera_motion = 0;
};
enum class ChainCase : uint8_t {
  SeparatedBoth,  // Fig. 7 (a): neither chain crosses the dividing line
  OneCrosses,     // Fig. 7 (b)
  BothCross,      // Fig. 7 (c): resolved at template level (Fig. 7 (d))
};
const char* chainCaseName(ChainCase c);
struct ChainPairResult {
  ChainCase kase = ChainCase::BothCross;
  Relation relation = Relation::Ambiguous;  // chain 1 = A, chain 2 = B
};
ChainPairResult chainPlanesRelation(const PlaneTestInput& plane1, const PlaneTestInput& plane2);

// Fig. 7 (d), as the report states it for zero-width chains: in the plane of the
// chain nearer the camera (chain 1 here), with the camera projected into it and
// the point where chain 2 pierces it: if the segment between them passes
// through chain 1 (the convex hull of its points in the plane), chain 1 comes
// first (returns AOccludesB), else chain 2 (BOccludesA). Disjoint if chain 2
// does not pierce the plane. Diagnostic; the graph uses the template test.
Relation fig7dRule(const Eigen::Vector3d& plane_normal,
                   const std::vector<Eigen::Vector3d>& chain1_points,
                   const std::vector<Eigen::Vector3d>& chain2_polyline,
                   const Eigen::Vector3d& camera_centre = Eigen::Vector3d::Zero());

// --- The occlusion graph and its order ---------------------------------------
struct OcclusionEdge {
  int occluder = -1, occluded = -1;  // link indices: occluder will-occlude occluded
  VisibilityRule rule = VisibilityRule::Extent;
};
struct OcclusionAmbiguity {
  int a = -1, b = -1;  // a < b
  VisibilityRule rule = VisibilityRule::Extent;
  // Image area (pixels) where the two template outlines overlap at the current
  // state: 0 means the choice cannot change this frame's composite.
  double overlap_px = 0;
};
// Chain-level diagnostics for one frame (Fig. 7 and the palm volume).
struct ChainPairInfo {
  std::string chain_a, chain_b;             // chain_a == root link's chain for the palm test
  bool palm = false;                        // palm vs chain_b
  ChainCase kase = ChainCase::BothCross;    // Fig. 7 case (chain pairs)
  Relation relation = Relation::Ambiguous;  // at chain level, before template tests
  bool tip_in_swept_volume = false;     // palm test: the chain tip lies in the palm's swept volume
  Relation fig7d = Relation::Disjoint;  // chain pairs in case (c): the report's line test
};

struct VisibilityOrder {
  int num_links = 0;
  std::vector<int> order;  // link indices, most visible first
  std::vector<OcclusionEdge> edges;
  std::vector<OcclusionAmbiguity> ambiguities;
  // Occlusion cycles (Fig. 11): strongly connected sets of links. `cycles` are
  // those of the graph over the motion interval (no order holds for all of it);
  // `current_cycles` those left among pairs whose outlines overlap now (no order
  // holds even for this state). With cycles, `order` sorts only the edges of
  // overlapping pairs (and is the DFS order if those are acyclic).
  std::vector<std::vector<int>> cycles;
  std::vector<std::vector<int>> current_cycles;
  std::vector<ChainPairInfo> chains;
  std::vector<uint8_t> relation;  // num_links^2: relation(a, b) bits
  std::vector<uint8_t> rule;      // num_links^2: VisibilityRule per pair

  Relation relationOf(int a, int b) const {
    return static_cast<Relation>(relation[static_cast<size_t>(a) * num_links + b]);
  }
  VisibilityRule ruleOf(int a, int b) const {
    return static_cast<VisibilityRule>(rule[static_cast<size_t>(a) * num_links + b]);
  }
  bool valid() const { return cycles.empty(); }
  std::vector<int> positions() const;  // positions()[link] = index in order
};

// Precomputes per-model data (template hulls, joint paths, chains, which
// parent/child pairs Eq. 5 applies to) and computes the order per frame.
class VisibilityAnalyzer {
 public:
  VisibilityAnalyzer(const HandModel& model, const VisibilityConfig& config = {});
  ~VisibilityAnalyzer();
  VisibilityAnalyzer(VisibilityAnalyzer&&) noexcept;
  VisibilityAnalyzer& operator=(VisibilityAnalyzer&&) noexcept;

  // `velocity`: per-frame state change in update coordinates (stateDifference of
  // the last two states; numDofs entries) or empty for zero. `pose`: the forward
  // kinematics of `state` if the caller has it. `previous`: last frame's result;
  // pairs the graph leaves free keep their previous relative order (so the order
  // changes only when an occlusion event forces it). Throws InputError on a
  // velocity of the wrong size or non-finite input.
  VisibilityOrder compute(const Camera& camera, const HandState& state,
                          const Eigen::VectorXd& velocity, const Pose* pose = nullptr,
                          const VisibilityOrder* previous = nullptr);

  const HandModel& model() const;
  const VisibilityConfig& config() const;
  // Whether Eq. 5 applies between `link` and its parent (a hinge in both template
  // planes with the templates on either side of it).
  bool revoluteApplies(int link) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// One-shot convenience (rebuilds the per-model data each call; the tracker
// should keep a VisibilityAnalyzer or use makeVisibilityOrderFn).
VisibilityOrder computeVisibility(const HandModel& model, const Camera& camera,
                                  const HandState& state, const Eigen::VectorXd& velocity,
                                  const VisibilityConfig& config = {});

// --- Occlusion events ----------------------------------------------------------
struct OcclusionEvent {
  bool order_changed = false;
  bool graph_changed = false;
  std::vector<std::pair<int, int>>
      swapped;  // (now first, now second), pairs with an edge or ambiguity
  std::vector<OcclusionEdge> edges_added, edges_removed;
  std::vector<std::pair<int, int>> ambiguities_added, ambiguities_removed;
  std::string description;  // one line for the log and the JSON "events"; empty if nothing changed
  bool happened() const { return order_changed || graph_changed; }
};
OcclusionEvent occlusionEvent(const HandModel& model, const VisibilityOrder& previous,
                              const VisibilityOrder& current);

// The per-frame use: keeps last frame's result as the tie-break for the next
// and the event between them. One instance per thread (the tracker thread).
class VisibilitySequence {
 public:
  explicit VisibilitySequence(const HandModel& model, const VisibilityConfig& config = {});
  const VisibilityOrder& update(const Camera& camera, const HandState& state,
                                const Eigen::VectorXd& velocity, const Pose* pose = nullptr);
  const VisibilityOrder& current() const { return current_; }
  // Between the last two update() calls; empty after the first.
  const OcclusionEvent& lastEvent() const { return event_; }
  // The tracker evaluated an alternative order (ambiguity policy) and kept it:
  // it becomes this frame's order and next frame's tie-break. Must be a
  // permutation of the links; throws InputError otherwise.
  void choose(const std::vector<int>& order);
  void reset();  // forget the previous frame (after a loss / re-initialisation)
  const HandModel& model() const { return analyzer_.model(); }
  VisibilityAnalyzer& analyzer() { return analyzer_; }

 private:
  VisibilityAnalyzer analyzer_;
  VisibilityOrder current_;
  OcclusionEvent event_;
  bool have_ = false;
};

// For TrackerConfig::order_fn: a callable owning one VisibilitySequence (stable
// tie-breaks across frames). Call it from one thread only.
std::function<std::vector<int>(const HandModel&, const Camera&, const HandState&,
                               const Eigen::VectorXd&)>
makeVisibilityOrderFn(const HandModel& model, const VisibilityConfig& config = {});

// Depth-first topological sort of App. A over n vertices, visiting roots and
// neighbours in `visit_order` (the last-visited root ends up first) and asking
// will_occlude(u, v) only for unvisited v. Returns most visible first.
std::vector<int> dfsOrder(int n, const std::vector<int>& visit_order,
                          const std::function<bool(int, int)>& will_occlude);
// Strongly connected components with more than one vertex (occlusion cycles).
std::vector<std::vector<int>> occlusionCycles(int n, const std::vector<OcclusionEdge>& edges);

// --- Ambiguity policy ----------------------------------------------------------
// The order for the other outcome of ambiguous pair (a, b): the pair swapped,
// every graph edge still respected, other pairs kept as close to `v.order` as
// possible. nullopt if no such order exists (the swap would close a cycle).
std::optional<std::vector<int>> alternativeOrder(const VisibilityOrder& v, int a, int b);
// One alternative per ambiguity (those that exist), in v.ambiguities order.
std::vector<std::vector<int>> alternativeOrders(const VisibilityOrder& v);

std::vector<std::string> orderNames(const HandModel& model, const std::vector<int>& order);

}  // namespace digiteyes
