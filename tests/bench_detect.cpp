// The hand detector's speed (core/detect, issue 16): one palm-detector
// inference on a letterboxed 640x480 frame (with decoding and NMS), one
// landmark inference on a rotated 224x224 crop (with the crop and the
// back-projection; also with --detector-flip's second, mirrored run), and a tracking-mode detect() (the crop from the last
// landmarks: what runs per frame while the hand is held). The frame is the
// real video's first frame when ../shared/data/asl-hand is there, else a
// synthetic full-hand frame. OpenCV's thread count is a counter
// (`opencv_threads`); `--threads N` in the arguments sets it (cv::setNumThreads).
#include <benchmark/benchmark.h>

#include <cstring>
#include <filesystem>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/detect/hand_detector.hpp"
#include "core/synth/scenarios.hpp"

namespace {

using namespace digiteyes;

cv::Mat benchFrame() {
  static const cv::Mat frame = [] {
    cv::Mat f;
    cv::VideoCapture cap(std::string(DIGITEYES_SHARED_DIR) + "/data/asl-hand/asl_hand.25fps.mp4");
    if (cap.isOpened() && cap.read(f) && !f.empty()) return f.clone();  // read() may wrap the decoder's buffer
    return SyntheticSequence("full-hand", {640, 480}, 1, DIGITEYES_DATA_DIR).render(0).image;
  }();
  return frame;
}

detect::HandDetector& detector() {
  static detect::HandDetector d(detect::defaultDetectorConfig(DIGITEYES_DATA_DIR));
  return d;
}

void counters(benchmark::State& state) {
  state.counters["opencv_threads"] = cv::getNumThreads();
  state.counters["frame_w"] = benchFrame().cols;
  state.counters["frame_h"] = benchFrame().rows;
}

void BM_PalmInference(benchmark::State& state) {
  const cv::Mat f = benchFrame();
  size_t palms = 0;
  for (auto _ : state) {
    const auto p = detector().detectPalms(f);
    palms = p.size();
    benchmark::DoNotOptimize(palms);
  }
  counters(state);
  state.counters["palms"] = static_cast<double>(palms);
}
BENCHMARK(BM_PalmInference)->Unit(benchmark::kMillisecond)->UseRealTime();

// `det`'s landmark network on the crop of the frame's hand (found by the
// plain detector, palm + landmarks).
void landmarkLoop(benchmark::State& state, detect::HandDetector& det) {
  const cv::Mat f = benchFrame();
  detector().reset();
  const detect::HandDetection first = detector().detect(f);  // palm + landmarks: the crop to reuse
  const detect::HandRect rect = detect::rectFromLandmarks(first.keypoints2d);
  int misses = 0;
  for (auto _ : state) {
    const detect::HandDetection d = det.landmarks(f, rect);
    misses += !d.found;
  }
  counters(state);
  state.counters["misses"] = misses;  // crops without a hand: 0 expected
}

void BM_LandmarkInference(benchmark::State& state) { landmarkLoop(state, detector()); }
BENCHMARK(BM_LandmarkInference)->Unit(benchmark::kMillisecond)->UseRealTime();

// The same crop with --detector-flip (DetectorConfig::flip_average): the
// network also on the mirrored crop, the two readings averaged.
void BM_LandmarkInferenceFlip(benchmark::State& state) {
  static detect::HandDetector flipping = [] {
    detect::DetectorConfig c = detect::defaultDetectorConfig(DIGITEYES_DATA_DIR);
    c.flip_average = true;
    return detect::HandDetector(c);
  }();
  landmarkLoop(state, flipping);
}
BENCHMARK(BM_LandmarkInferenceFlip)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_DetectTracking(benchmark::State& state) {
  const cv::Mat f = benchFrame();
  detector().reset();
  detector().detect(f);
  int palm_runs = 0;
  for (auto _ : state) {
    const detect::HandDetection d = detector().detect(f);
    palm_runs += d.from_palm;
  }
  counters(state);
  state.counters["palm_runs"] = palm_runs;
}
BENCHMARK(BM_DetectTracking)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_DetectFromNothing(benchmark::State& state) {
  const cv::Mat f = benchFrame();
  for (auto _ : state) {
    detector().reset();
    benchmark::DoNotOptimize(detector().detect(f).presence);
  }
  counters(state);
}
BENCHMARK(BM_DetectFromNothing)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

int main(int argc, char** argv) {
  // --threads N (before Google Benchmark's own flags): OpenCV's worker threads.
  std::vector<char*> rest;
  for (int i = 0; i < argc; ++i) {
    if (std::strcmp(argv[i], "--threads") == 0 && i + 1 < argc) {
      cv::setNumThreads(std::atoi(argv[++i]));
      continue;
    }
    rest.push_back(argv[i]);
  }
  int n = static_cast<int>(rest.size());
  benchmark::Initialize(&n, rest.data());
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
