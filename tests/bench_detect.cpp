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

#include "core/detect/detection_fit.hpp"
#include "core/detect/guided_tracker.hpp"
#include "core/detect/hand_detector.hpp"
#include "core/ik.hpp"
#include "core/model.hpp"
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

// The model fitted to the frame's detection (the full hand, 21 keypoints; a
// camera with the focal length at the image height): from scratch, as a
// start or a re-acquisition fits it (16 palm orientations, the least bent of
// the good solutions kept) on 1 and on 2 threads (IkOptions::threads, 2 by
// default), and from a given state (the near fit).
const detect::HandDetection& benchDetection() {
  static const detect::HandDetection d = [] {
    detector().reset();
    return detector().detect(benchFrame());
  }();
  return d;
}

Camera benchCamera() {
  const cv::Mat f = benchFrame();
  Camera cam;
  cam.width = f.cols;
  cam.height = f.rows;
  cam.fx = cam.fy = f.rows;
  cam.cx = (f.cols - 1) / 2.0;
  cam.cy = (f.rows - 1) / 2.0;
  return cam;
}

void BM_FitDetectionFromScratch(benchmark::State& state) {
  const detect::HandDetection& d = benchDetection();
  const HandModel m = detect::modelForDetection(loadModel(std::string(DIGITEYES_DATA_DIR) + "/models/full-hand.yaml"), d, false);
  const Camera cam = benchCamera();
  IkOptions o;
  o.threads = static_cast<int>(state.range(0));
  IkResult r;
  for (auto _ : state) {
    r = detect::fitDetection(m, cam, d, nullptr, o);
    benchmark::ClobberMemory();  // (DoNotOptimize on a double lvalue garbles it with this GCC: google/benchmark#903)
  }
  state.counters["fit_ok"] = r.ok;
  state.counters["rms_px"] = r.rms;
}
BENCHMARK(BM_FitDetectionFromScratch)->ArgName("ik_threads")->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_FitDetectionFromAState(benchmark::State& state) {
  const detect::HandDetection& d = benchDetection();
  const HandModel m = detect::modelForDetection(loadModel(std::string(DIGITEYES_DATA_DIR) + "/models/full-hand.yaml"), d, false);
  const Camera cam = benchCamera();
  const HandState near = detect::fitDetection(m, cam, d, nullptr, IkOptions{}).state;
  for (auto _ : state) benchmark::DoNotOptimize(detect::fitDetection(m, cam, d, &near, IkOptions{}).rms);
}
BENCHMARK(BM_FitDetectionFromAState)->Unit(benchmark::kMillisecond)->UseRealTime();

// A re-acquisition on the tracker thread, whole: the guided tracker on
// full-hand 640x480 (started at frame 0's truth) put 80 mm off the hand, so
// that frame 1 is lost; the detector runs on it (its region from the lost
// state), the model is fitted from scratch, the frame is tracked again (and
// the templates recaptured when the kept ones do not match). What a camera
// run spends on the frame it loses.
void BM_Reacquisition(benchmark::State& state) {
  const SyntheticSequence seq("full-hand", {640, 480}, 1, DIGITEYES_DATA_DIR);
  const cv::Mat f0 = seq.render(0).image, f1 = seq.render(1).image;
  detect::GuideConfig guide;
  guide.pose_start_trust = 1;
  detect::GuidedTracker gt(seq.model(), seq.camera(), TrackerConfig{},
                           std::make_unique<detect::HandDetector>(detect::defaultDetectorConfig(DIGITEYES_DATA_DIR)),
                           guide);
  gt.start(f0, seq.frame(0).state);
  HandState off = seq.frame(0).state;
  off.camera_t_palm_mm.x() += 80;
  int reacquired = 0, recaptured = 0;
  for (auto _ : state) {
    gt.tracker().setState(off);
    const TrackOutput out = gt.trackWith(f1, std::nullopt);
    for (const auto& e : out.events) {
      reacquired += e.rfind("re-acquired", 0) == 0;
      recaptured += e.find("templates recaptured") != std::string::npos;
    }
  }
  state.counters["reacquired"] = benchmark::Counter(reacquired, benchmark::Counter::kAvgIterations);
  state.counters["recaptured"] = benchmark::Counter(recaptured, benchmark::Counter::kAvgIterations);
}
BENCHMARK(BM_Reacquisition)->Unit(benchmark::kMillisecond)->UseRealTime();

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
