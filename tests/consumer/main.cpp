// Tracks a rendered full-hand sequence through the installed digiteyes and
// checks it against the truth: no lost frame, median 2D keypoint error under
// 3 px (README "Use from C++"). Usage: consumer [FRAMES]; exit 0 when met.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "core/detect/guided_tracker.hpp"
#include "core/error.hpp"
#include "core/synth/scenarios.hpp"

int main(int argc, char** argv) {
  using namespace digiteyes;
  const int frames = argc > 1 ? std::atoi(argv[1]) : 30;
  const std::string data = CONSUMER_DATA_DIR;  // the package's digiteyes_DATA_DIR
  try {
    const SyntheticSequence seq("full-hand", {640, 480}, 1, data);  // frames with their truth
    const RenderedFrame first = seq.render(0);
    const HandState start =
        stateFromNamed(seq.model(), {first.truth.state.begin(), first.truth.state.end()},
                       HandState::rest(seq.model()), "truth");
    // The tracker, with the hand detector to re-acquire a lost track.
    detect::GuidedTracker tracker(
        seq.model(), seq.camera(), TrackerConfig{},
        std::make_unique<detect::HandDetector>(detect::defaultDetectorConfig(data)));
    tracker.start(first.image, start);
    std::vector<double> err;
    int lost = 0;
    for (int i = 0; i < std::min(frames, seq.numFrames()); ++i) {
      const RenderedFrame f = i == 0 ? first : seq.render(i);
      const FrameRecord r =
          tracker.record(tracker.track(f.image), i, f.truth.t);  // the JSON line's fields
      lost += r.lost;
      for (const auto& [name, truth] : f.truth.keypoints2d)
        if (const Eigen::Vector2d* p = r.keypoint2d(name)) err.push_back((*p - truth).norm());
    }
    if (err.empty()) throw InputError("no keypoints compared");
    std::sort(err.begin(), err.end());
    const double median = err[err.size() / 2], p95 = err[err.size() * 95 / 100];
    std::printf("consumer: %d frames, %d lost, 2D keypoints median %.2f px, p95 %.2f px\n", frames,
                lost, median, p95);
    return lost == 0 && median < 3.0 ? 0 : 1;
  } catch (const InputError& e) {
    std::fprintf(stderr, "consumer: %s\n", e.what());
    return 2;
  }
}
