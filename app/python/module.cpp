// The Python module `digiteyes` (app/python holds the bindings and nothing
// else; their tests are in tests/python). A Tracker from a model, a camera and
// an initial pose (or the hand detector), fed numpy frames (H x W x 3 uint8 BGR
// as OpenCV gives them, or H x W uint8 gray); track() returns the frame's
// record as core/record's JSON line parsed into Python objects, so the field
// names are the file format's (README "Use from Python"). The HandDetector
// returns `digiteyes detect`'s line (detect::detectionRecord); Sequence renders
// core/synth's scenarios with their truth; imread reads an image file. The
// project's InputError arrives as digiteyes.Error (a ValueError) with the same
// message; frames are checked at the door (dtype, shape, contiguity, size).
//
// Thread: each Tracker or HandDetector is used by one Python thread at a time
// (the GIL is released while it tracks or detects).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <chrono>
#include <cstring>
#include <map>
#include <memory>
#include <optional>
#include <string>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/camera.hpp"
#include "core/data_dir.hpp"
#include "core/detect/detection_fit.hpp"
#include "core/detect/guided_tracker.hpp"
#include "core/detect/hand_detector.hpp"
#include "core/error.hpp"
#include "core/ik.hpp"
#include "core/init.hpp"
#include "core/keypoint_fit.hpp"
#include "core/model.hpp"
#include "core/record.hpp"
#include "core/state.hpp"
#include "core/synth/scenarios.hpp"
#include "core/tracker.hpp"

namespace py = pybind11;

namespace digiteyes::python {

namespace {

// The record as Python objects: the JSON line itself, parsed (no second list of field names).
py::object toPython(const FrameRecord& r) {
  return py::module_::import("json").attr("loads")(toJsonLine(r));
}

std::string shapeText(const py::array& a) {
  std::string s = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

// A copy of a frame the caller passed: numpy uint8, H x W x 3 (BGR) or H x W
// (gray), C-contiguous; anything else is an InputError saying what is wrong.
// Non-contiguous arrays are refused rather than copied, so that a view in the
// wrong layout (a transpose, an RGB flip frame[..., ::-1]) is never taken
// silently for BGR.
cv::Mat frameFrom(const py::handle& obj) {
  if (!py::isinstance<py::array>(obj))
    throw InputError(
        "frame: expected a numpy array (H x W x 3 uint8 BGR, or H x W uint8 gray), got " +
        py::str(py::type::of(obj).attr("__name__")).cast<std::string>());
  const auto a = py::reinterpret_borrow<py::array>(obj);
  if (a.dtype().kind() != 'u' || a.itemsize() != 1)
    throw InputError("frame: expected dtype uint8 (8-bit BGR or gray), got " +
                     py::str(a.dtype()).cast<std::string>());
  if (!(a.ndim() == 2 || (a.ndim() == 3 && a.shape(2) == 3)))
    throw InputError("frame: expected shape (H, W, 3) (BGR) or (H, W) (gray), got " + shapeText(a));
  if (a.shape(0) < 1 || a.shape(1) < 1) throw InputError("frame: empty, shape " + shapeText(a));
  if (a.shape(0) > 65536 || a.shape(1) > 65536)
    throw InputError("frame: shape " + shapeText(a) + " is larger than 65536 pixels a side");
  if (!(a.flags() & py::array::c_style))
    throw InputError(
        "frame: the array is not C-contiguous (a slice, transpose or flipped view, shape " +
        shapeText(a) + "); pass numpy.ascontiguousarray(frame)");
  const int rows = static_cast<int>(a.shape(0)), cols = static_cast<int>(a.shape(1));
  const cv::Mat view(rows, cols, a.ndim() == 3 ? CV_8UC3 : CV_8UC1, const_cast<void*>(a.data()),
                     static_cast<size_t>(a.strides(0)));
  return view.clone();  // the tracker and detector may keep it past this call
}

py::array_t<uint8_t> toNumpy(const cv::Mat& m) {
  cv::Mat c = m.isContinuous() ? m : m.clone();
  py::array_t<uint8_t> a(m.channels() == 1
                             ? std::vector<py::ssize_t>{m.rows, m.cols}
                             : std::vector<py::ssize_t>{m.rows, m.cols, m.channels()});
  std::memcpy(a.mutable_data(), c.data, c.total() * c.elemSize());
  return a;
}

void checkFrameSize(const cv::Mat& m, const Camera& cam) {
  if (m.cols != cam.width || m.rows != cam.height)
    throw InputError("frame: " + std::to_string(m.cols) + "x" + std::to_string(m.rows) +
                     " (shape (" + std::to_string(m.rows) + ", " + std::to_string(m.cols) +
                     ", ...)), but the camera is " + std::to_string(cam.width) + "x" +
                     std::to_string(cam.height) + ": every frame must have the camera's size");
}

// A keyword argument as T, or an InputError naming it and what it should be.
template <class T>
T castArg(const py::object& o, const char* name, const char* expected) {
  try {
    return o.cast<T>();
  } catch (const py::cast_error&) {
    throw InputError(std::string(name) + ": expected " + expected + ", got " +
                     py::str(py::repr(o)).cast<std::string>().substr(0, 80));
  }
}

Camera cameraFromFov(double fov_deg, int width, int height) {
  if (!(fov_deg > 1 && fov_deg < 179))
    throw InputError("fov: expected degrees in (1, 179), got " + std::to_string(fov_deg));
  if (width < 1 || height < 1 || width > 65536 || height > 65536)
    throw InputError("size: expected (WIDTH, HEIGHT) in pixels, got (" + std::to_string(width) +
                     ", " + std::to_string(height) + ")");
  return Camera::fromFov(fov_deg, width, height);
}

// camera= (a calibration YAML path or a digiteyes.Camera) or fov= with size=.
Camera cameraArg(const py::object& camera, const py::object& fov, const py::object& size) {
  if (!camera.is_none() && !fov.is_none()) throw InputError("camera and fov: give one of them");
  if (py::isinstance<py::str>(camera)) return loadCamera(camera.cast<std::string>());
  if (py::isinstance<Camera>(camera)) return camera.cast<Camera>();
  if (!camera.is_none())
    throw InputError("camera: expected a path (OpenCV calibration YAML) or a digiteyes.Camera");
  if (!fov.is_none()) {
    if (size.is_none()) throw InputError("fov: needs size=(WIDTH, HEIGHT), the frames' size in pixels");
    const auto wh = castArg<std::pair<int, int>>(size, "size", "(WIDTH, HEIGHT) in pixels");
    return cameraFromFov(castArg<double>(fov, "fov", "degrees"), wh.first, wh.second);
  }
  throw InputError(
      "no camera: pass camera=PATH (OpenCV calibration YAML; `digiteyes calibrate` makes "
      "one), a digiteyes.Camera, or fov=DEG with size=(WIDTH, HEIGHT)");
}

// The side a hand= argument names: "" (None), "left" or "right".
std::string handArg(const py::object& hand) {
  const std::string side = hand.is_none() ? "" : castArg<std::string>(hand, "hand", "'left' or 'right'");
  if (!side.empty() && side != "left" && side != "right")
    throw InputError("hand: expected 'left' or 'right' (or None: either), got '" + side + "'");
  return side;
}

detect::DetectorConfig detectorConfig(const py::object& models, bool flip) {
  const std::string folder = models.is_none() ? "" : castArg<std::string>(models, "models", "a folder path");
  return detect::detectorConfigFor(folder, dataDir(), flip);  // flip: --detector-flip
}

double secondsSince(std::optional<std::chrono::steady_clock::time_point>& t0) {
  const auto now = std::chrono::steady_clock::now();
  if (!t0) t0 = now;
  return std::chrono::duration<double>(now - *t0).count();
}

// digiteyes.Tracker: a GuidedTracker started on the first frame, from the
// initial pose or (init None) from the hand detector, which also re-acquires.
class PyTracker {
 public:
  PyTracker(const py::object& camera, const py::object& fov, const py::object& size,
            const py::object& model, const py::object& init, bool detector,
            const py::object& detector_models, int threads, int detect_every, const py::object& hand,
            bool detector_flip, const py::object& evidence_models) {
    cam_ = cameraArg(camera, fov, size);
    if (detect_every < 0 || detect_every > 1000)
      throw InputError("detect_every: expected 0..1000 frames, got " + std::to_string(detect_every));
    if (threads < 1 || threads > 64)
      throw InputError("threads: expected 1..64, got " + std::to_string(threads));
    // hand: the person's hand (`track --hand`): the model mirrored to it, and
    // never mirrored again (neither an init's keypoints nor the detector choose).
    const std::string side = handArg(hand);
    HandModel m = loadModelForHand(
        model.is_none() ? defaultModelPath() : castArg<std::string>(model, "model", "a path"), side);
    if (py::isinstance<py::str>(init) && init.cast<std::string>() != "detect") {
      // An init file: a state, or keypoints the model is fitted to (either hand, as
      // `track --init`).
      const std::string path = init.cast<std::string>();
      const IkResult r = initialState(m, cam_, loadInit(path), side.empty());
      if (!r.ok) throw InputError(path + ": the model could not be fitted to the keypoints");
      m = r.model;
      state_ = r.state;
    } else if (py::isinstance<py::dict>(init)) {
      const auto named =
          castArg<std::map<std::string, double>>(init, "init", "a dict of state name: number");
      state_ = stateFromNamed(m, named, HandState::rest(m), "init");
    } else if (!init.is_none() && !py::isinstance<py::str>(init)) {
      throw InputError(
          "init: expected a path to an init JSON, a dict of state values (name: value), or None / "
          "\"detect\" (the hand detector)");
    }
    if (!state_ && !detector)
      throw InputError(
          "init: without a pose the tracker starts from the hand detector, but detector=False; "
          "pass init=PATH or a dict of state values");
    TrackerConfig cfg;
    cfg.threads = threads;
    // As `track`'s defaults (--evidence auto): the detector's keypoints are
    // evidence on every `detect_every`-th frame when it started the track,
    // none after a given pose (here on the calling thread: the same record
    // for the same frames on every run).
    detect::GuideConfig guide;
    guide.detect_every = detect_every;
    guide.pose_start_trust = 0;
    guide.keep_side = !side.empty();
    guided_ = std::make_unique<detect::GuidedTracker>(
        std::move(m), cam_, cfg,
        detector ? std::make_unique<detect::HandDetector>(detectorConfig(detector_models, detector_flip))
                 : nullptr,
        guide);
    // The evidence's networks (`track --evidence-models`): "full" unless detector_models is given.
    if (detector && detect_every > 0) {
      const auto name = [](const py::object& o, const char* what) {
        return o.is_none() ? std::string() : castArg<std::string>(o, what, "a name or a folder path");
      };
      const std::string ev = detect::evidenceNetworks(name(evidence_models, "evidence_models"),
                                                      name(detector_models, "detector_models"));
      guided_->setEvidenceDetector(
          std::make_unique<detect::HandDetector>(detectorConfig(py::str(ev), detector_flip)));
    }
  }

  py::object track(const py::handle& frame, const py::object& t) {
    const cv::Mat image = frameFrom(frame);
    checkFrameSize(image, cam_);
    const double t_s = t.is_none() ? secondsSince(t0_) : castArg<double>(t, "t", "seconds");
    FrameRecord rec;
    {
      py::gil_scoped_release nogil;
      if (!guided_->started()) {
        if (state_) {
          guided_->start(image, *state_);
        } else if (const std::string why = guided_->startFromDetector(image); !why.empty()) {
          rec = detect::GuidedTracker::waitingRecord(frames_++, t_s, why);
        }
      }
      if (guided_->started()) rec = guided_->record(guided_->track(image), frames_++, t_s);
    }
    return toPython(rec);
  }

  bool started() const { return guided_->started(); }
  int reacquisitions() const { return guided_->reacquisitions(); }
  const Camera& camera() const { return cam_; }
  std::vector<std::string> stateNames() const { return digiteyes::stateNames(guided_->model()); }
  std::vector<std::string> keypointNames() const { return guided_->model().keypointNames(); }
  std::string side() const { return guided_->model().side == Side::Left ? "left" : "right"; }

 private:
  Camera cam_;
  std::optional<HandState> state_;  // the initial pose; none: from the detector
  std::unique_ptr<detect::GuidedTracker> guided_;
  int64_t frames_ = 0;
  std::optional<std::chrono::steady_clock::time_point> t0_;
};

// digiteyes.Fitter: the model fitted to 2D keypoints, one call per frame,
// each started from the last fit (core/keypoint_fit, as `digiteyes fit`).
class PyFitter {
 public:
  PyFitter(const py::object& camera, const py::object& fov, const py::object& size, const py::object& model,
           const py::object& hand, bool fit_palm)
      : fitter_(loadModelForHand(model.is_none() ? defaultModelPath() : castArg<std::string>(model, "model", "a path"),
                                 handArg(hand)),
                cameraArg(camera, fov, size), [&] {
                  KeypointFitOptions o;
                  o.fit_palm_once = fit_palm;
                  return o;
                }()) {}
  py::object fit(const py::object& keypoints, const py::object& t) {
    const auto kp = castArg<std::map<std::string, std::pair<double, double>>>(
        keypoints, "keypoints", "a dict of keypoint name: (x, y) in pixels");
    FrameRecord in;
    in.frame = frames_++;
    in.t = t.is_none() ? 0.0 : castArg<double>(t, "t", "seconds");
    for (const auto& [name, p] : kp) in.keypoints2d.emplace_back(name, Eigen::Vector2d(p.first, p.second));
    FrameRecord out;
    {
      py::gil_scoped_release nogil;
      out = fitter_.fit(in);
    }
    return toPython(out);
  }
  std::string side() const { return fitter_.model().side == Side::Left ? "left" : "right"; }

 private:
  KeypointFitter fitter_;
  int64_t frames_ = 0;
};

class PyDetector {
 public:
  PyDetector(const py::object& models, bool flip) : det_(detectorConfig(models, flip)) {}
  py::object detect(const py::handle& frame, const py::object& t) {
    const cv::Mat image = frameFrom(frame);
    const double t_s = t.is_none() ? secondsSince(t0_) : castArg<double>(t, "t", "seconds");
    FrameRecord rec;
    {
      py::gil_scoped_release nogil;
      rec = detect::detectionRecord(det_.detect(image), image.cols, image.rows);
    }
    rec.frame = frames_++;
    rec.t = t_s;
    return toPython(rec);
  }
  void reset() { det_.reset(); }

 private:
  detect::HandDetector det_;
  int64_t frames_ = 0;
  std::optional<std::chrono::steady_clock::time_point> t0_;
};

}  // namespace

}  // namespace digiteyes::python

PYBIND11_MODULE(digiteyes, m) {
  using namespace digiteyes;
  using namespace digiteyes::python;
  m.doc() =
      "digiteyes: the layered-template hand tracker (Rehg & Kanade's DigitEyes) and MediaPipe "
      "Hands' detector; frames are numpy uint8 arrays, H x W x 3 BGR or H x W gray.";
  py::register_exception<InputError>(m, "Error", PyExc_ValueError);
  m.attr("__version__") = DIGITEYES_VERSION;
  m.attr("KEYPOINT_NAMES") = keypointConvention();
  m.def("data_dir", &dataDir,
        "The shipped data folder (models/, the detector's networks, the default camera).");
  m.def(
      "imread",
      [](const std::string& path) {
        const cv::Mat image = cv::imread(path, cv::IMREAD_COLOR);
        if (image.empty())
          throw InputError(path +
                           ": cannot read the image (missing, or not an image OpenCV decodes)");
        return toNumpy(image);
      },
      py::arg("path"),
      "An image file as H x W x 3 uint8 BGR (OpenCV's imread), for programs without cv2.");
  m.def(
      "scenarios",
      [] {
        std::vector<std::string> names;
        for (const auto& s : scenarios()) names.push_back(s.name);
        return names;
      },
      "The names of the synthetic scenarios (digiteyes.Sequence).");

  py::class_<Camera>(m, "Camera", "A pinhole camera with OpenCV's distortion (k1, k2, p1, p2, k3).")
      .def_static("load", &loadCamera, py::arg("path"), "From OpenCV's calibration YAML.")
      .def_static("from_fov", &cameraFromFov, py::arg("fov"), py::arg("width"), py::arg("height"),
                  "From a horizontal field of view (degrees) and the image size; no distortion.")
      .def(
          "save", [](const Camera& c, const std::string& path) { saveCamera(c, path); },
          py::arg("path"))
      .def_readwrite("fx", &Camera::fx)
      .def_readwrite("fy", &Camera::fy)
      .def_readwrite("cx", &Camera::cx)
      .def_readwrite("cy", &Camera::cy)
      .def_readwrite("k1", &Camera::k1)
      .def_readwrite("k2", &Camera::k2)
      .def_readwrite("p1", &Camera::p1)
      .def_readwrite("p2", &Camera::p2)
      .def_readwrite("k3", &Camera::k3)
      .def_readwrite("width", &Camera::width)
      .def_readwrite("height", &Camera::height)
      .def("__repr__", [](const Camera& c) {
        return "digiteyes.Camera(" + std::to_string(c.width) + "x" + std::to_string(c.height) +
               ", fx=" + std::to_string(c.fx) + ", fy=" + std::to_string(c.fy) + ")";
      });

  py::class_<PyTracker>(
      m, "Tracker",
      "The tracker. camera: a path to OpenCV's calibration YAML or a digiteyes.Camera (or fov "
      "in degrees with size=(W, H)); model: a hand model YAML (default: the full hand); init: "
      "a path to an init JSON (state or keypoints), a dict of state values, or None / "
      "\"detect\" to start from the hand detector (which also re-acquires a lost track unless "
      "detector=False; when it started the track, its keypoints are evidence on every "
      "detect_every-th frame, as `digiteyes track`'s defaults; 0: never); hand: 'left' or "
      "'right' to fix the model's hand (default None: the init's keypoints or the detector choose); "
      "detector_flip: as --detector-flip (the landmark network also on the mirrored crop); "
      "evidence_models: the networks of the keypoint evidence, as --evidence-models (default None: "
      "'full' unless detector_models is given, then those).")
      .def(py::init<py::object, py::object, py::object, py::object, py::object, bool, py::object,
                    int, int, py::object, bool, py::object>(),
           py::arg("camera") = py::none(), py::kw_only(), py::arg("fov") = py::none(),
           py::arg("size") = py::none(), py::arg("model") = py::none(),
           py::arg("init") = py::none(), py::arg("detector") = true,
           py::arg("detector_models") = py::none(), py::arg("threads") = 1,
           py::arg("detect_every") = 2, py::arg("hand") = py::none(), py::arg("detector_flip") = false,
           py::arg("evidence_models") = py::none())
      .def("track", &PyTracker::track, py::arg("frame"), py::arg("t") = py::none(),
           "Tracks one frame; returns its record (the JSON line's fields: frame, t, state, "
           "keypoints2d, keypoints3d, keypoints_visible, links, visibility_order, residual, "
           "confidence, iterations, ms, lost, events, ...). t: seconds (default: since the "
           "first frame).")
      .def_property_readonly("started", &PyTracker::started)
      .def_property_readonly("reacquisitions", &PyTracker::reacquisitions)
      .def_property_readonly("camera", &PyTracker::camera)
      .def_property_readonly("state_names", &PyTracker::stateNames)
      .def_property_readonly("keypoint_names", &PyTracker::keypointNames)
      .def_property_readonly("side", &PyTracker::side,
                             "The model's hand, as started (the detector may mirror it).");

  py::class_<PyDetector>(
      m, "HandDetector",
      "MediaPipe Hands' palm and landmark networks; models: a folder of palm_detection.onnx "
      "and hand_landmark.onnx (default: the shipped ones); flip: as --detector-flip (the landmark "
      "network also on the crop mirrored left to right, the two readings averaged).")
      .def(py::init<py::object, bool>(), py::arg("models") = py::none(), py::kw_only(), py::arg("flip") = false)
      .def("detect", &PyDetector::detect, py::arg("frame"), py::arg("t") = py::none(),
           "One frame (any size); returns `digiteyes detect`'s line: lost, presence, handedness "
           "(P(right)), keypoints2d (when usable), ms, events.")
      .def("reset", &PyDetector::reset,
           "Forget the hand: the next frame starts with the palm detector.");

  py::class_<PyFitter>(
      m, "Fitter",
      "The hand model fitted to 2D keypoints, frame by frame, each fit started from the last "
      "(inverse kinematics, no image; as `digiteyes fit`): joint angles and metric 3D for the "
      "keypoints of any detector.")
      .def(py::init<py::object, py::object, py::object, py::object, py::object, bool>(),
           py::arg("camera") = py::none(), py::arg("fov") = py::none(), py::arg("size") = py::none(),
           py::arg("model") = py::none(), py::arg("hand") = py::none(), py::arg("fit_palm") = false)
      .def("fit", &PyFitter::fit, py::arg("keypoints"), py::arg("t") = py::none(),
           "keypoints: {name: (x, y)} in pixels (the names of KEYPOINT_NAMES, as a line's "
           "keypoints2d); returns the line: state, keypoints2d (the model's), keypoints3d (mm), "
           "residual (the fit's RMS px), or lost with an event saying why.")
      .def_property_readonly("hand", &PyFitter::side, "'left' or 'right': the side the model is fitted as.");

  py::class_<SyntheticSequence>(
      m, "Sequence", "A synthetic scenario rendered with its truth by the independent renderer.")
      .def(py::init([](const std::string& scenario, std::pair<int, int> size, uint64_t seed) {
             return SyntheticSequence(scenario, cv::Size(size.first, size.second), seed, dataDir());
           }),
           py::arg("scenario"), py::arg("size") = std::pair<int, int>(640, 480),
           py::arg("seed") = 1)
      .def("__len__", &SyntheticSequence::numFrames)
      .def_property_readonly("fps", &SyntheticSequence::fps)
      .def_property_readonly("camera", &SyntheticSequence::camera)
      .def_property_readonly("model_path", &SyntheticSequence::modelPath)
      .def(
          "render",
          [](const SyntheticSequence& s, int i) {
            if (i < 0 || i >= s.numFrames())
              throw py::index_error("frame " + std::to_string(i) + " outside 0.." +
                                    std::to_string(s.numFrames() - 1));
            RenderedFrame f;
            {
              py::gil_scoped_release nogil;
              f = s.render(i);
            }
            return py::make_tuple(toNumpy(f.image), toPython(f.truth));
          },
          py::arg("i"), "Frame i: (image H x W x 3 uint8 BGR, truth record).");
}
