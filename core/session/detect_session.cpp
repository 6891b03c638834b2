// The worker side of `digiteyes detect`; see detect_session.hpp.
#include "core/session/detect_session.hpp"

#include <cstdio>
#include <iostream>

#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

#include "core/detect/detection_fit.hpp"
#include "core/detect/draw_detection.hpp"
#include "core/error.hpp"
#include "core/ik.hpp"
#include "core/kinematics.hpp"

namespace digiteyes::session {

DetectSession::DetectSession(DetectSessionConfig cfg) : o_(std::move(cfg)) {}
DetectSession::~DetectSession() = default;

void DetectSession::prepare() {
  detector_ =
      std::make_unique<detect::HandDetector>(o_.detector);  // InputError naming a missing model
  if (!o_.camera_path.empty() && !(o_.fov > 0)) file_camera_ = loadCamera(o_.camera_path);
  if (o_.synth_camera && !file_camera_ && !(o_.fov > 0)) file_camera_ = o_.synth_camera;
  fit_ = o_.fit && (file_camera_ || o_.fov > 0);
  if (fit_) model_ = loadModelForHand(o_.model_path, o_.hand);
  writer_ = openLineSinks(o_.out, o_.open_out);  // nullptr without --out
  if (!o_.overlay_dir.empty()) makeOutputFolder(o_.overlay_dir, "--overlay-dir");
}

DetectStep DetectSession::process(const Frame& frame) {
  DetectStep step;
  if (stopping_) return step;
  step.have = true;
  FrameRecord& r = step.rec;
  r.frame = frame.index;
  r.t = static_cast<double>(frame.t_ns) * 1e-9;
  if (frame.skipped || frame.image.empty()) {
    std::cerr << "digiteyes: warning: frame " << frame.index << " skipped: " << frame.note << "\n";
    r.skipped = true;
    r.lost = true;
    ++skipped_;
    return step;
  }
  if (fit_ && !cam_) {
    cam_ = file_camera_ ? *file_camera_
                        : cameraFromOptions("", o_.fov, frame.image.cols, frame.image.rows);
    if (cam_->width != frame.image.cols || cam_->height != frame.image.rows)
      throw InputError(o_.source + ": frames are " + std::to_string(frame.image.cols) + "x" +
                       std::to_string(frame.image.rows) + ", but the camera is " +
                       std::to_string(cam_->width) + "x" + std::to_string(cam_->height));
  }
  const detect::HandDetection d = detector_->detect(frame.image);
  step.rec = detect::detectionRecord(d, frame.image.cols, frame.image.rows);  // as the Python module's
  r.frame = frame.index;
  r.t = static_cast<double>(frame.t_ns) * 1e-9;
  const bool ok = !r.lost;
  if (!ok && d.found) ++ignored_;
  if (ok) {
    ++found_;
    if (fit_) {
      const HandModel m = detect::modelForDetection(model_, d, !o_.hand.empty());
      const bool same_side = last_fit_ && last_side_ == m.side;
      IkResult fit = detect::fitDetection(m, *cam_, d, same_side ? &*last_fit_ : nullptr);
      if (fit.ok && fit.state.allFinite()) {
        last_fit_ = fit.state;
        last_side_ = m.side;
        for (const auto& [n, v] : stateToNamed(fit.model, fit.state)) r.state.emplace_back(n, v);
        const auto kp3 = keypoints3d(fit.model, forwardKinematics(fit.model, fit.state));
        const auto kn = fit.model.keypointNames();
        for (size_t i = 0; i < kn.size() && i < kp3.size(); ++i)
          r.keypoints3d.emplace_back(kn[i], kp3[i]);
        r.residual = fit.rms;
        r.extra["fit_rms_px"] = fit.rms;
      }
    }
  } else {
    last_fit_.reset();
  }
  ms_.add(d.ms);
  if (!o_.overlay_dir.empty() || o_.overlay_video) writeOverlay(frame, d, ok);
  return step;
}

bool DetectSession::sink(const DetectStep& step) {
  if (!step.have) return false;
  if (writer_) writer_->write(step.rec);
  ++count_;
  if (o_.max_frames > 0 && count_ >= o_.max_frames) {
    stopping_ = true;
    return true;
  }
  return false;
}

void DetectSession::flush(bool failed) {
  closeOutputs(writer_.get(), o_.overlay_video.get(), failed);
}

std::string DetectSession::summary() const {
  char buf[400];
  std::snprintf(
      buf, sizeof buf,
      "digiteyes: %lld frames, hand found in %lld, %lld skipped, %lld detections ignored (NaN or "
      "outside the frame); detector %.1f ms/frame mean, %.1f median (OpenCV threads %d)\n",
      static_cast<long long>(count_), static_cast<long long>(found_),
      static_cast<long long>(skipped_), static_cast<long long>(ignored_), ms_.mean(),
      ms_.quantile(0.5), cv::getNumThreads());
  return buf + outputsReport(writer_.get(), o_.overlay_video.get());
}

void DetectSession::writeOverlay(const Frame& frame, const detect::HandDetection& d, bool ok) {
  cv::Mat ov = overlayCanvas(frame.image);
  char status[200];
  std::snprintf(status, sizeof status, "frame %lld  %s  presence %.2f  %s %.2f  %.1f ms%s",
                static_cast<long long>(frame.index), ok ? "hand" : "no hand", d.presence,
                d.right() ? "right" : "left", d.handedness, d.ms, d.from_palm ? "  palm" : "");
  detect::HandDetection shown = d;
  shown.found = ok;
  detect::drawDetection(ov, shown, status);
  writeOverlayOut(ov, frame.index, o_.overlay_dir, o_.overlay_video.get());
}

}  // namespace digiteyes::session
