// Per-frame cost of the visibility order (core/visibility) for the full hand:
// the tracker's call (VisibilitySequence::update, with last frame's order and
// the state velocity) over the full-hand and stop-gesture scenarios, random
// poses, and the general App. A test alone. docs/visibility.md records the
// figures and the command.
#include <random>

#include <benchmark/benchmark.h>

#include "core/synth/scenarios.hpp"
#include "core/visibility.hpp"

using namespace digiteyes;

namespace {

struct Frames {
  HandModel model;
  Camera camera;
  std::vector<HandState> states;
  std::vector<Eigen::VectorXd> velocities;
  std::vector<Pose> poses;
};

Frames scenarioFrames(const std::string& name) {
  const SyntheticSequence seq(name, cv::Size(640, 480), 1, DIGITEYES_DATA_DIR);
  Frames f{seq.model(), seq.camera(), {}, {}, {}};
  for (int i = 0; i < seq.numFrames(); ++i) {
    f.states.push_back(seq.frame(i).state);
    f.velocities.push_back(i ? stateDifference(f.model, f.states[i - 1], f.states[i])
                             : Eigen::VectorXd::Zero(f.model.numDofs()));
    f.poses.push_back(forwardKinematics(f.model, f.states.back()));
  }
  return f;
}

Frames randomFrames() {
  Frames f{loadModel(std::string(DIGITEYES_DATA_DIR) + "/models/full-hand.yaml"),
           Camera::fromFov(60, 640, 480),
           {},
           {},
           {}};
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(0, 1);
  for (int i = 0; i < 256; ++i) {
    HandState s = HandState::rest(f.model);
    for (size_t j = 0; j < f.model.joints.size(); ++j)
      s.joints_rad[j] = f.model.joints[j].min_rad +
                        u(rng) * (f.model.joints[j].max_rad - f.model.joints[j].min_rad);
    s.camera_R_palm =
        s.camera_R_palm *
        Eigen::Quaterniond(expSO3(Eigen::Vector3d(u(rng) - .5, u(rng) - .5, u(rng) - .5)));
    f.states.push_back(s);
    f.velocities.push_back(Eigen::VectorXd::Zero(f.model.numDofs()));
    f.poses.push_back(forwardKinematics(f.model, s));
  }
  return f;
}

void run(benchmark::State& st, const Frames& f, const VisibilityConfig& cfg) {
  VisibilitySequence seq(f.model, cfg);
  size_t i = 0, ambiguities = 0, frames = 0;
  for (auto _ : st) {
    const VisibilityOrder& v = seq.update(f.camera, f.states[i], f.velocities[i], &f.poses[i]);
    benchmark::DoNotOptimize(v.order.data());
    ambiguities += v.ambiguities.size();
    ++frames;
    i = (i + 1) % f.states.size();
  }
  st.counters["ambiguities/frame"] = double(ambiguities) / std::max<size_t>(frames, 1);
}

void BM_FullHandScenario(benchmark::State& st) {
  static const Frames f = scenarioFrames("full-hand");
  run(st, f, {});
}
void BM_StopGestureScenario(benchmark::State& st) {
  static const Frames f = scenarioFrames("stop-gesture");
  run(st, f, {});
}
void BM_RandomPoses(benchmark::State& st) {
  static const Frames f = randomFrames();
  run(st, f, {});
}
void BM_FullHandGeneralOnly(benchmark::State& st) {
  static const Frames f = scenarioFrames("full-hand");
  VisibilityConfig cfg;
  cfg.kinematic_rules = false;
  run(st, f, cfg);
}
void BM_FullHandWithKinematics(benchmark::State& st) {
  // The same, including the forward kinematics the call would do without a pose.
  static const Frames f = scenarioFrames("full-hand");
  VisibilitySequence seq(f.model);
  size_t i = 0;
  for (auto _ : st) {
    benchmark::DoNotOptimize(seq.update(f.camera, f.states[i], f.velocities[i]).order.data());
    i = (i + 1) % f.states.size();
  }
}

}  // namespace

BENCHMARK(BM_FullHandScenario)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_StopGestureScenario)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_RandomPoses)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FullHandGeneralOnly)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FullHandWithKinematics)->Unit(benchmark::kMicrosecond);
BENCHMARK_MAIN();
