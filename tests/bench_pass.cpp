// Cost of the tracker's passes and frames (issue 6): per iteration, the
// list-priority reference pass against the one-pass scan-line kernel (H, b, E
// on the same inputs), the one-pass E-only pass the line search uses, and the
// kernel's residual-only mode (E alone over the same composited pixels: the
// floor); for the 9-DOF (seed-curl, two-finger.yaml) and full (full-hand)
// models at 640x480 and 1280x720. Then a full-hand frame and its breakdown
// (LoG over the hand's region, visibility order, passes, solve) on one core,
// and tracking throughput on two. The inputs are the scenarios' own rendered
// frames (core/scenarios); setup goes through the Tracker's public API as
// tests/test_onepass.cpp does. scripts/bench builds this in release, runs it
// and writes the table; docs/performance.md records the figures.
#include <algorithm>
#include <chrono>
#include <ctime>
#include <map>
#include <memory>

#include <Eigen/Cholesky>
#include <benchmark/benchmark.h>

#include "core/log_filter.hpp"
#include "core/onepass.hpp"
#include "core/synth/scenarios.hpp"
#include "core/tracker.hpp"
#include "core/visibility.hpp"

using namespace digiteyes;

namespace {

struct Scene {
  HandModel model;
  Camera camera;
  std::vector<cv::Mat> frames;
  std::vector<HandState> truth;
};

// `count` frames of a scenario at a size, rendered once: spread over the
// sequence (poses and overlaps vary), or the first ones (for tracking).
const Scene& scene(const std::string& name, cv::Size size, int count, bool spread) {
  static std::map<std::string, std::unique_ptr<Scene>> cache;
  const std::string key = name + "/" + std::to_string(size.width) + "x" + std::to_string(size.height) + "/" +
                          std::to_string(count) + (spread ? "s" : "");
  auto& slot = cache[key];
  if (!slot) {
    const SyntheticSequence seq(name, size, 1, DIGITEYES_DATA_DIR);
    slot = std::make_unique<Scene>(Scene{seq.model(), seq.camera(), {}, {}});
    const int n = std::min(count, seq.numFrames());
    for (int i = 0; i < n; ++i) {
      const int k = spread ? i * (seq.numFrames() - 1) / std::max(n - 1, 1) : i;
      slot->frames.push_back(seq.render(k).image);
      slot->truth.push_back(seq.frame(k).state);
    }
  }
  return *slot;
}

const char* scenarioOf(int model) { return model == 0 ? "seed-curl" : "full-hand"; }
cv::Size sizeOf(int s) { return s == 0 ? cv::Size(640, 480) : cv::Size(1280, 720); }

// A tracker initialised on frame 0 at its truth, with frame k prepared
// (filtered) around its truth; the pass inputs at the truth of frame k, as the
// tracker builds them for an iteration.
struct PassSetup {
  const Scene* sc;
  std::unique_ptr<Tracker> tracker;
  HandState state;
  std::vector<int> order;
  std::vector<LinkWarp> warps;
  PassInput in;
  PassConfig pcfg;
};

std::unique_ptr<PassSetup> passSetup(int model, int size, int frame) {
  auto p = std::make_unique<PassSetup>();
  p->sc = &scene(scenarioOf(model), sizeOf(size), 5, true);
  const Scene& s = *p->sc;
  TrackerConfig cfg;
  cfg.max_width = 0;  // the pass at the frame's own size (the default would halve 1280x720)
  p->tracker = std::make_unique<Tracker>(s.model, s.camera, cfg);
  p->tracker->initialise(s.frames[0], s.truth[0]);
  p->state = s.truth[frame];
  p->tracker->prepare(s.frames[frame], p->state);
  p->order = p->tracker->orderFor(p->state, Eigen::VectorXd::Zero(s.model.numDofs()));
  p->pcfg = cfg.pass_config;
  p->warps = computeWarps(s.model, s.camera, p->state, cfg.deformation, cfg.pass_config.ramp_px,
                          &p->tracker->planeOffsets());
  p->in.image = &p->tracker->filtered(0);
  p->in.roi = p->tracker->roi(0);
  p->in.warps = &p->warps;
  p->in.order = p->order;
  p->in.num_dofs = s.model.numDofs();
  p->in.tpl.assign(s.model.links.size(), nullptr);
  const auto& views = p->tracker->templates().levels[0].views;
  for (size_t j = 0; j < s.model.links.size(); ++j)
    if (!views[j].empty()) p->in.tpl[j] = &views[j][0];
  return p;
}

enum class Kind { Reference, OnePass, OnePassEnergy, ResidualOnly, Warps, Evaluate };

// Arguments: model (0 two-finger, 1 full-hand), size (0 640x480, 1 1280x720).
void passBench(benchmark::State& st, Kind kind) {
  const int model = static_cast<int>(st.range(0)), size = static_cast<int>(st.range(1));
  // The middle frame of the five: overlapping templates in full-hand.
  static std::map<int, std::unique_ptr<PassSetup>> setups;
  auto& p = setups[model * 2 + size];
  if (!p) p = passSetup(model, size, 2);
  OnePassKernel kernel(1);
  double E = 0;
  long pixels = 0;
  for (auto _ : st) {
    switch (kind) {
      case Kind::Reference: {
        PassOutput o = referencePass(p->in, p->pcfg, true);
        E = o.ne.E, pixels = o.ne.pixels;
        break;
      }
      case Kind::OnePass: {
        PassOutput o = kernel.run(p->in, p->pcfg, true);
        E = o.ne.E, pixels = o.ne.pixels;
        break;
      }
      case Kind::OnePassEnergy: {
        PassOutput o = kernel.run(p->in, p->pcfg, false);
        E = o.ne.E, pixels = o.ne.pixels;
        break;
      }
      case Kind::ResidualOnly: {
        const OnePassKernel::Residual r = kernel.residual(p->in, p->pcfg);
        E = r.E, pixels = r.pixels;
        break;
      }
      case Kind::Warps: {
        auto w = computeWarps(p->sc->model, p->sc->camera, p->state, Deformation::Perspective,
                              p->pcfg.ramp_px, &p->tracker->planeOffsets());
        benchmark::DoNotOptimize(w.data());
        break;
      }
      case Kind::Evaluate: {
        // What one tracker iteration's Jacobian pass costs through the public
        // API: warps, pass input (kinematics, views) and the pass.
        PassOutput o = p->tracker->evaluate(p->state, 0, true, &p->order);
        E = o.ne.E, pixels = o.ne.pixels;
        break;
      }
    }
    benchmark::DoNotOptimize(E);
  }
  st.counters["roi_px"] = p->in.roi.area();
  st.counters["pixels"] = double(pixels);
  st.counters["dofs"] = p->in.num_dofs;
  st.SetLabel(std::string(model == 0 ? "two-finger" : "full-hand") + " " + (size == 0 ? "640x480" : "1280x720"));
}

// The one-pass Jacobian and residual-only passes on full-hand 640x480 with
// the row bands on `threads` threads (wall time: what 2 cores give a pass).
void BM_PassThreads(benchmark::State& st) {
  static std::unique_ptr<PassSetup> p;
  if (!p) p = passSetup(1, 0, 2);
  const bool jacobian = st.range(0) != 0;
  OnePassKernel kernel(static_cast<int>(st.range(1)));
  for (auto _ : st) {
    if (jacobian) benchmark::DoNotOptimize(kernel.run(p->in, p->pcfg, true).ne.E);
    else benchmark::DoNotOptimize(kernel.residual(p->in, p->pcfg).E);
  }
  st.SetLabel(jacobian ? "full-hand 640x480 Jacobian" : "full-hand 640x480 residual-only");
}

void BM_PassReference(benchmark::State& st) { passBench(st, Kind::Reference); }
void BM_PassOnePass(benchmark::State& st) { passBench(st, Kind::OnePass); }
void BM_PassOnePassEnergy(benchmark::State& st) { passBench(st, Kind::OnePassEnergy); }
void BM_PassResidualOnly(benchmark::State& st) { passBench(st, Kind::ResidualOnly); }
void BM_Warps(benchmark::State& st) { passBench(st, Kind::Warps); }
void BM_Evaluate(benchmark::State& st) { passBench(st, Kind::Evaluate); }

// --- A full-hand frame and its parts, one core --------------------------------

// The full-hand scenario's first frames at 640x480 (consecutive: tracking).
constexpr int kTrackFrames = 90;
const Scene& trackScene() { return scene("full-hand", cv::Size(640, 480), kTrackFrames, false); }

// Tracks the pre-rendered frames in order; at the end of the run it starts
// again from frame 0 at the truth (templates kept).
struct TrackLoop {
  const Scene& sc;
  std::unique_ptr<Tracker> tracker;
  size_t i = 1;
  explicit TrackLoop(int threads, bool issue_frame = false) : sc(trackScene()) {
    TrackerConfig cfg;
    cfg.threads = threads;
    if (issue_frame) {
      // The issue's frame: LoG over the hand's region, the order, 5 LM
      // iterations at full size (no pyramid, no finger re-search).
      cfg.pyramid_levels = 1;
      cfg.finger_search = false;
    }
    tracker = std::make_unique<Tracker>(sc.model, sc.camera, cfg);
    tracker->initialise(sc.frames[0], sc.truth[0]);
  }
  TrackOutput next() {
    if (i >= sc.frames.size()) {
      tracker->setState(sc.truth[0]);
      i = 1;
    }
    return tracker->track(sc.frames[i++]);
  }
};

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// CPU time of this thread, ms (the frame on one core, whatever else runs).
double threadCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

void frameBench(benchmark::State& st, bool issue_frame) {
  TrackLoop loop(1, issue_frame);
  std::vector<double> total, cpu, filter, order, pass, solve;
  double iterations = 0, passes = 0, lost = 0;
  for (auto _ : st) {
    const double c0 = threadCpuMs();
    TrackOutput o = loop.next();
    cpu.push_back(threadCpuMs() - c0);
    total.push_back(o.timings.total_ms);
    filter.push_back(o.timings.filter_ms);
    order.push_back(o.timings.order_ms);
    pass.push_back(o.timings.pass_ms);
    solve.push_back(o.timings.solve_ms);
    iterations += o.iterations;
    passes += o.passes;
    lost += o.lost;
  }
  const double n = double(total.size());
  // Medians over the frames: wall clock (the tracker's own timings) and CPU.
  st.counters["median_ms"] = median(total);
  st.counters["median_cpu_ms"] = median(cpu);
  st.counters["filter_ms"] = median(filter);
  st.counters["order_ms"] = median(order);
  st.counters["pass_ms"] = median(pass);
  st.counters["solve_ms"] = median(solve);
  st.counters["iterations"] = iterations / n;
  st.counters["passes"] = passes / n;
  st.counters["lost"] = lost / n;
}
// The defaults (pyramid 2, finger re-search), and the issue's frame definition.
void BM_FrameFullHand(benchmark::State& st) { frameBench(st, false); }
void BM_FrameIssueSettings(benchmark::State& st) { frameBench(st, true); }

// The parts alone, at frame 45 of full-hand 640x480 around its truth.
struct FrameParts {
  const Scene& sc;
  std::unique_ptr<Tracker> tracker;
  HandState state;
  Eigen::VectorXd velocity;
  FrameParts() : sc(trackScene()) {
    TrackerConfig cfg;
    tracker = std::make_unique<Tracker>(sc.model, sc.camera, cfg);
    tracker->initialise(sc.frames[0], sc.truth[0]);
    state = sc.truth[45];
    velocity = stateDifference(sc.model, sc.truth[44], sc.truth[45]);
    tracker->prepare(sc.frames[45], state);
  }
};
FrameParts& frameParts() {
  static FrameParts p;
  return p;
}

void BM_FrameLoG(benchmark::State& st) {
  // The LoG over the hand's region of the level image (the tracker's roi).
  FrameParts& p = frameParts();
  cv::Mat gray, out;
  toGrayFloat(p.sc.frames[45], gray);
  const cv::Rect roi = p.tracker->roi(0);
  for (auto _ : st) {
    logFilter(gray, roi, FilterConfig{}, out);
    benchmark::DoNotOptimize(out.data);
  }
  st.counters["roi_px"] = roi.area();
}
void BM_FramePrepare(benchmark::State& st) {
  // Everything before the order: gray, pyramid, hand region, LoG.
  FrameParts& p = frameParts();
  for (auto _ : st) p.tracker->prepare(p.sc.frames[45], p.state);
}
void BM_FrameOrder(benchmark::State& st) {
  FrameParts& p = frameParts();
  for (auto _ : st) benchmark::DoNotOptimize(p.tracker->orderFor(p.state, p.velocity).data());
}
void BM_Initialise(benchmark::State& st) {
  // A template capture at frame 45's truth (Tracker::initialise: the order, the
  // LoG over the whole hand, every link's template on both pyramid levels with
  // its hidden texels filled): what a start, a re-acquisition's recapture and
  // a template refresh cost beside the frame's tracking.
  FrameParts& p = frameParts();
  Tracker t(p.sc.model, p.sc.camera, TrackerConfig{});
  for (auto _ : st) t.initialise(p.sc.frames[45], p.state);
}
void BM_FrameSolve(benchmark::State& st) {
  // One Levenberg-Marquardt step's linear algebra: damped LDLT of the n x n system.
  FrameParts& p = frameParts();
  p.tracker->prepare(p.sc.frames[45], p.state);
  PassOutput o = p.tracker->evaluate(p.state, 0, true);
  const Eigen::MatrixXd H = o.ne.fullH();
  for (auto _ : st) {
    Eigen::MatrixXd A = H;
    A.diagonal() += 1e-2 * H.diagonal().cwiseMax(1e-9);
    Eigen::VectorXd d = -A.ldlt().solve(o.ne.b);
    benchmark::DoNotOptimize(d.data());
  }
}

// Tracking throughput on full-hand 640x480 (frames/s = items_per_second), the
// one-pass kernel's row bands on `threads` threads.
void BM_TrackThroughput(benchmark::State& st) {
  TrackLoop loop(static_cast<int>(st.range(0)));
  for (auto _ : st) benchmark::DoNotOptimize(loop.next().state.joints_rad.data());
  st.SetItemsProcessed(st.iterations());
}

void passArgs(benchmark::internal::Benchmark* b) {
  b->ArgNames({"model", "size"});
  for (int m : {0, 1})
    for (int s : {0, 1}) b->Args({m, s});
  b->Unit(benchmark::kMicrosecond);
}

}  // namespace

BENCHMARK(BM_PassReference)->Apply(passArgs);
BENCHMARK(BM_PassOnePass)->Apply(passArgs);
BENCHMARK(BM_PassOnePassEnergy)->Apply(passArgs);
BENCHMARK(BM_PassResidualOnly)->Apply(passArgs);
BENCHMARK(BM_PassThreads)->ArgNames({"jacobian", "threads"})->Args({1, 1})->Args({1, 2})->Args({0, 1})->Args({0, 2})
    ->UseRealTime()->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Warps)->Apply(passArgs);
BENCHMARK(BM_Evaluate)->Apply(passArgs);
BENCHMARK(BM_FrameFullHand)->Unit(benchmark::kMillisecond)->Iterations(2 * kTrackFrames);
BENCHMARK(BM_FrameIssueSettings)->Unit(benchmark::kMillisecond)->Iterations(2 * kTrackFrames);
BENCHMARK(BM_FrameLoG)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FramePrepare)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FrameOrder)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Initialise)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FrameSolve)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_TrackThroughput)->ArgName("threads")->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)
    ->Iterations(2 * kTrackFrames)->UseRealTime();
BENCHMARK_MAIN();
