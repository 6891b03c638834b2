// Regressions from fuzzing (tests/fuzz, docs/reliability.md). Every input kept
// in tests/fuzz/regressions/<target>/ (crashes, hangs and sanitizer reports the
// fuzzers found, plus hand-made variants) is replayed through the same code as
// the fuzz targets (tests/fuzz/fuzz_targets.cpp): it must be rejected with an
// InputError or accepted, never crash, abort or hang. The seed corpus must be
// accepted. Then the messages of the fixed loaders are checked one by one.
// Under the asan preset this runs with AddressSanitizer + UBSan as well.
#include <gtest/gtest.h>
#include <libdeflate.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <thread>

#include "core/camera.hpp"
#include "core/error.hpp"
#include "core/init.hpp"
#include "core/model.hpp"
#include "core/record.hpp"
#include "core/templates.hpp"
#include "core/yaml_util.hpp"
#include "tests/fuzz/fuzz_targets.hpp"
#include "tests/test_util.hpp"

using namespace digiteyes;
namespace fs = std::filesystem;

namespace {

const fs::path kFuzzDir = DIGITEYES_FUZZ_DIR;

std::string readAll(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The hangs were infinite loops inside OpenCV: a regression would block the
// test forever, so a watchdog ends the process with the file's name instead.
class Watchdog {
 public:
  explicit Watchdog(std::chrono::seconds limit) : thread_([this, limit] { run(limit); }) {}
  ~Watchdog() {
    {
      std::lock_guard<std::mutex> lock(m_);
      done_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  void arm(const std::string& what) {
    std::lock_guard<std::mutex> lock(m_);
    what_ = what;
    deadline_ = std::chrono::steady_clock::now() + limit_;
    cv_.notify_all();
  }

 private:
  void run(std::chrono::seconds limit) {
    std::unique_lock<std::mutex> lock(m_);
    limit_ = limit;
    deadline_ = std::chrono::steady_clock::now() + limit;
    while (!done_) {
      if (cv_.wait_until(lock, deadline_) == std::cv_status::timeout && !done_ &&
          std::chrono::steady_clock::now() >= deadline_) {
        std::fprintf(stderr, "FAIL: %s did not finish within %lld s (a parser hang is back)\n", what_.c_str(),
                     static_cast<long long>(limit_.count()));
        std::fflush(stderr);
        std::_Exit(1);
      }
    }
  }
  std::mutex m_;
  std::condition_variable cv_;
  bool done_ = false;
  std::string what_ = "setup";
  std::chrono::seconds limit_{0};
  std::chrono::steady_clock::time_point deadline_;
  std::thread thread_;
};

std::vector<fs::path> filesIn(const fs::path& dir) {
  std::vector<fs::path> out;
  if (!fs::is_directory(dir)) return out;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_regular_file()) out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

const char* kTargets[] = {"model", "camera", "init", "templates", "jsonl"};

}  // namespace

TEST(FuzzRegressions, EveryKeptInputIsHandledWithoutCrashOrHang) {
  Watchdog dog(std::chrono::seconds(60));
  int replayed = 0;
  for (const char* t : kTargets) {
    fuzz::Target target = fuzz::targetByName(t);
    ASSERT_NE(target, nullptr) << t;
    for (const auto& f : filesIn(kFuzzDir / "regressions" / t)) {
      const std::string bytes = readAll(f);
      dog.arm(f.string());
      // Accepted or rejected with an InputError are both fine; anything else
      // escapes (failing the test) or aborts (failing it louder).
      EXPECT_NO_THROW(target(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size())) << f;
      ++replayed;
    }
  }
  // The fuzzers found crashes in the model, camera and init loaders.
  EXPECT_GE(replayed, 10);
}

// The seeds are real files (shipped, or written by digiteyes itself): all accepted.
TEST(FuzzRegressions, SeedCorpusIsAccepted) {
  Watchdog dog(std::chrono::seconds(60));
  std::vector<std::pair<std::string, fs::path>> seeds;
  for (const char* t : kTargets)
    for (const auto& f : filesIn(kFuzzDir / "corpus" / t)) seeds.emplace_back(t, f);
  for (const auto& f : filesIn(test::data("models"))) seeds.emplace_back("model", f);
  seeds.emplace_back("camera", test::data("camera-640x480.yaml"));
  for (const char* t : kTargets) {
    int n = 0;
    for (const auto& [target, f] : seeds) n += target == t;
    EXPECT_GT(n, 0) << "no seed for " << t;
  }
  for (const auto& [target, f] : seeds) {
    const std::string bytes = readAll(f);
    dog.arm(f.string());
    EXPECT_TRUE(fuzz::targetByName(target)(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size()))
        << target << " rejects its seed " << f;
  }
}

namespace {

template <class F>
std::string messageOf(F f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no InputError)";
}

struct TempFile {
  fs::path path;
  TempFile(const std::string& name, const std::string& text)
      : path(fs::temp_directory_path() / ("digiteyes-regression-" + std::to_string(::getpid()) + "-" + name)) {
    std::ofstream(path, std::ios::binary) << text;
  }
  ~TempFile() { fs::remove(path); }
};

const std::string kCameraMatrix =
    "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
    "   data: [ 554.2, 0., 319.5, 0., 554.2, 239.5, 0., 0., 1. ]\n";
const std::string kCameraHead = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n" + kCameraMatrix;

}  // namespace

// OpenCV 4.6's YAML parser let std::length_error escape on an empty key.
TEST(LoaderMessages, EmptyYamlKeyIsASyntaxError) {
  std::string m = messageOf([] { parseModel("a:\n  - b: 1\n    :\n", "m.yaml"); });
  EXPECT_NE(m.find("m.yaml"), std::string::npos) << m;
  EXPECT_NE(m.find("YAML syntax error"), std::string::npos) << m;
}

// ... and looped forever on a '-' line after the first document, and recursed
// once per '[' until the stack overflowed.
TEST(LoaderMessages, YamlShapesThatHangOrOverflowOpenCvAreRejected) {
  Watchdog dog(std::chrono::seconds(30));
  EXPECT_EQ(messageOf([] { parseModel("a: 1\n...\n-x\n", "m.yaml"); }),
            "m.yaml: line 2: only one YAML document is supported (unexpected '...')");
  EXPECT_EQ(messageOf([] { parseModel("name: x\n---\n- y\n", "m.yaml"); }),
            "m.yaml: line 2: only one YAML document is supported (unexpected '---')");
  EXPECT_EQ(messageOf([] { parseModel(" a: 1\nxyz\n-b\n", "m.yaml"); }),
            "m.yaml: line 1: the top-level mapping must start at column 0");
  EXPECT_EQ(messageOf([] { parseModel("{a: 1}\n-b\n", "m.yaml"); }),
            "m.yaml: line 2: text after the top-level collection");
  EXPECT_EQ(messageOf([] { parseModel("a: " + std::string(100000, '['), "m.yaml"); }),
            "m.yaml: line 1: collections nested more than 64 levels deep (every '- ', ':' and bracket counts, in quotes and comments too)");
  // What is allowed: a header, one leading '---', comments, quoted brackets.
  EXPECT_NO_THROW(checkYamlShape("%YAML:1.0\n---\n# c\na: \"[[[\"\nb: [1, [2, 3]]\n", "ok.yaml"));
  // The shipped files pass.
  EXPECT_NO_THROW(loadModel(test::data("models/full-hand.yaml")));
  EXPECT_NO_THROW(loadCamera(test::data("camera-640x480.yaml")));
}

// ... and recursed once per block level, which it opens for every '-' entry
// and every ':' on a line (tests/fuzz/regressions/templates: 41 KB lines of
// dashes): the stack overflowed at a few 10^4. Levels add up over the
// indentation; 64 are allowed.
TEST(LoaderMessages, DeepBlockNestingIsRejected) {
  Watchdog dog(std::chrono::seconds(30));
  const auto repeat = [](const std::string& s, int n) {
    std::string out;
    for (int i = 0; i < n; ++i) out += s;
    return out;
  };
  const std::string deep = "m.yaml: line 2: collections nested more than 64 levels deep (every '- ', ':' and bracket counts, in quotes and comments too)";
  EXPECT_EQ(messageOf([&] { parseModel("a:\n   " + std::string(40000, '-') + "\n", "m.yaml"); }), deep);
  EXPECT_EQ(messageOf([&] { parseModel("a:\n  " + repeat("- ", 40000) + "x\n", "m.yaml"); }), deep);
  EXPECT_EQ(messageOf([&] { parseModel("a:\n " + repeat("b: ", 40000) + "1\n", "m.yaml"); }), deep);
  EXPECT_EQ(messageOf([&] { parseModel("a:\n " + repeat("b:", 40000) + "1\n", "m.yaml"); }), deep);
  // A '{' or a quote inside a plain scalar opens nothing: what follows still counts.
  EXPECT_EQ(messageOf([&] { parseModel("a:\n   x{" + std::string(40000, '-') + "\n", "m.yaml"); }), deep);
  EXPECT_EQ(messageOf([&] { parseModel("a:\n ba'" + repeat("b:", 40000) + "1\n", "m.yaml"); }), deep);
  // fuzz_templates (stack-overflow-quote-opening-a-line-5a95c8e9): a quote at
  // the start of a line after "X{---" hid 40 KB of dashes from a count that
  // modelled quotes; quotes and brackets now hide nothing.
  EXPECT_EQ(messageOf([&] { parseModel("a:\n   -X{--\n'\"" + std::string(40000, '-') + "\n", "m.yaml"); }),
            "m.yaml: line 3: collections nested more than 64 levels deep (every '- ', ':' and bracket counts, in quotes and comments too)");
  EXPECT_EQ(messageOf([&] { parseModel("a: '" + repeat("- ", 40) + "'\nb: '" + repeat("c: ", 70) + "'\n", "m.yaml"); }),
            "m.yaml: line 2: collections nested more than 64 levels deep (every '- ', ':' and bracket counts, in quotes and comments too)");
  // 13 lines of 5 keys each, each line indented one more: 65 levels by line 13.
  std::string stairs = "a:\n";
  for (int i = 1; i <= 13; ++i) stairs += std::string(i, ' ') + repeat("k: ", 5) + "\n";
  EXPECT_EQ(messageOf([&] { checkYamlShape(stairs, "s.yaml"); }),
            "s.yaml: line 14: collections nested more than 64 levels deep (every '- ', ':' and bracket counts, in quotes and comments too)");
  // 64 levels pass (62 by indentation, a key and its flow list); numbers with
  // signs and dashes inside values are no levels.
  std::string ok;
  for (int i = 0; i < 62; ++i) ok += std::string(i, ' ') + "k" + std::to_string(i) + ":\n";
  ok += std::string(62, ' ') + "v: [-1, -2e-3, " + repeat("-4, ", 100) + "5]\n";
  EXPECT_NO_THROW(checkYamlShape(ok, "ok.yaml"));
  // One more is one too many: flow brackets add to the block levels.
  EXPECT_EQ(messageOf([&] { checkYamlShape(ok + std::string(62, ' ') + "w: [[1]]\n", "ok.yaml"); }),
            "ok.yaml: line 64: collections nested more than 64 levels deep (every '- ', ':' and bracket counts, in quotes and comments too)");
  ok += "name: a-b-c " + repeat("x-y ", 100) + "\n";
  EXPECT_NO_THROW(checkYamlShape(ok, "ok.yaml"));
}

// OpenCV allocated rows x cols before looking at the data: 80 GB for a typo.
TEST(LoaderMessages, MatrixHeaderIsCheckedBeforeAllocating) {
  TempFile f("huge.yaml",
             "image_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 100000\n"
             "   cols: 100000\n   dt: d\n   data: [ 1., 0., 0. ]\n");
  EXPECT_EQ(messageOf([&] { loadCamera(f.path.string()); }),
            f.path.string() + ": camera_matrix: matrix is 100000x100000x1 but has 3 numbers");
  TempFile g("wrongsize.yaml", kCameraHead +
                                   "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
                                   "   data: [ 0.1, 0.2 ]\n");
  EXPECT_NE(messageOf([&] { loadCamera(g.path.string()); }).find("distortion_coefficients: matrix is 1x5x1 but has 2"),
            std::string::npos);
}

TEST(LoaderMessages, CameraNumbersOutOfRange) {
  // image_width 1e300 was converted to int (undefined behaviour).
  TempFile f("width.yaml", "image_width: 1e300\nimage_height: 480\n" + kCameraMatrix);
  EXPECT_NE(messageOf([&] { loadCamera(f.path.string()); }).find("image_width: expected a whole number of pixels"),
            std::string::npos);
  TempFile g("nan.yaml", kCameraHead +
                             "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
                             "   data: [ .nan, 0., 0., 0., 0. ]\n");
  EXPECT_NE(messageOf([&] { loadCamera(g.path.string()); }).find("distortion_coefficients: not finite"),
            std::string::npos);
  // fuzz_camera: a focal length that overflows a float matrix (dt: f) became
  // +inf and loaded as a camera (tests/fuzz/regressions/camera/infinite-fy-float-matrix.yaml).
  TempFile h("inf.yaml", "image_width: 320\nimage_height: 240\ncamera_matrix: !!opencv-matrix\n   rows: 3\n"
                         "   cols: 3\n   dt: f\n   data: [ 277.1, 0., 159.5, 0., 277.1e3081, 119.5, 0., 0., 1. ]\n");
  EXPECT_NE(messageOf([&] { loadCamera(h.path.string()); }).find("camera_matrix: focal lengths must be positive and finite"),
            std::string::npos);
}

// A zero-size distortion matrix made reshape() throw cv::Exception: now it means no distortion.
TEST(LoaderMessages, EmptyDistortionMatrixIsNoDistortion) {
  TempFile f("emptyd.yaml", kCameraHead +
                                "distortion_coefficients: !!opencv-matrix\n   rows: 8\n   cols: 0\n   dt: d\n"
                                "   data: []\n");
  Camera c = loadCamera(f.path.string());
  EXPECT_FALSE(c.hasDistortion());
  EXPECT_DOUBLE_EQ(c.fx, 554.2);
}

// nlohmann::json throws out_of_range (not parse_error) for 1e400.
TEST(LoaderMessages, JsonNumberOverflowIsInputError) {
  std::string m = messageOf([] { parseInit("{\"state\": {\"palm_tz\": 1e400}}", "i.json"); });
  EXPECT_NE(m.find("i.json: not valid JSON"), std::string::npos) << m;
  m = messageOf([] { parseJsonLine("{\"frame\": 1, \"t\": -1e400}", "t.jsonl:3"); });
  EXPECT_NE(m.find("t.jsonl:3: not valid JSON"), std::string::npos) << m;
}

// frame and iterations were converted to integers unchecked.
TEST(LoaderMessages, JsonLineIntegersAreRangeChecked) {
  EXPECT_EQ(messageOf([] { parseJsonLine("{\"frame\": 1e300}", "t.jsonl:1"); }),
            "t.jsonl:1: frame: expected a whole number");
  EXPECT_EQ(messageOf([] { parseJsonLine("{\"frame\": 2.5}", "t.jsonl:1"); }),
            "t.jsonl:1: frame: expected a whole number");
  EXPECT_EQ(messageOf([] { parseJsonLine("{\"frame\": 3, \"iterations\": 1e20}", "t.jsonl:2"); }),
            "t.jsonl:2: iterations: expected a count");
  EXPECT_EQ(parseJsonLine("{\"frame\": 3, \"iterations\": 7}", "t").iterations, 7);
}

TEST(LoaderMessages, ModelNodesThatAreNotMappings) {
  const std::string head = "links:\n  - name: palm\n    length: 80\n    width: [70, 80]\n";
  EXPECT_EQ(messageOf([&] { parseModel("palm: 5\n" + head, "m.yaml"); }), "m.yaml: palm: expected a mapping");
  EXPECT_EQ(messageOf([&] {
              parseModel(head + "  - name: f\n    parent: palm\n    length: 40\n    width: [18, 16]\n    joints: [5]\n",
                         "m.yaml");
            }),
            "m.yaml: link 'f'.joints[0]: expected a mapping {name, axis, min_deg, max_deg}");
}

TEST(LoaderMessages, TemplateFileChecks) {
  TempFile notyaml("t.yml", "<?xml version=\"1.0\"?>\n<opencv_storage></opencv_storage>\n");
  EXPECT_NE(messageOf([&] { loadTemplates(notyaml.path.string()); }).find("not a digiteyes template file"),
            std::string::npos);
  TempFile hang("h.yml", "%YAML:1.0\ndigiteyes_templates: 1\n...\n-x\n");
  EXPECT_NE(messageOf([&] { loadTemplates(hang.path.string()); }).find("only one YAML document"), std::string::npos);
}

namespace {
std::string gzipped(const std::string& text) {
  libdeflate_compressor* c = libdeflate_alloc_compressor(6);
  std::string out(libdeflate_gzip_compress_bound(c, text.size()), '\0');
  out.resize(libdeflate_gzip_compress(c, text.data(), text.size(), out.data(), out.size()));
  libdeflate_free_compressor(c);
  return out;
}
}  // namespace

// A ".gz" template file (what the live view saves) went to OpenCV unchecked:
// gzip'd, any of the shapes above overflowed its stack. Now it is unpacked and
// checked as the plain text is.
TEST(LoaderMessages, GzippedTemplateFilesAreCheckedToo) {
  TemplateSet t;
  t.model_name = "two-finger";
  t.image_width = 8;
  t.image_height = 6;
  LinkTemplate v;
  v.link = 0;
  v.texel_mm = 0.5;
  v.origin_uv = {-1, -2};
  v.view_dir_link = {0, 0, -1};
  v.value = (cv::Mat_<float>(2, 3) << 1, -2, 3, -4.5f, 5, 6);
  v.valid = cv::Mat(2, 3, CV_8U, cv::Scalar(1));
  t.levels.resize(1);
  t.levels[0].views = {{v}};
  const fs::path out = fs::temp_directory_path() / ("digiteyes-regression-" + std::to_string(::getpid()) + "-t.yml.gz");
  saveTemplates(t, out.string());
  const TemplateSet back = loadTemplates(out.string());
  fs::remove(out);
  ASSERT_EQ(back.levels.size(), 1u);
  ASSERT_EQ(back.levels[0].views.size(), 1u);
  EXPECT_EQ(back.model_name, "two-finger");
  EXPECT_EQ(cv::norm(back.levels[0].views[0][0].value, v.value, cv::NORM_INF), 0.0);

  Watchdog dog(std::chrono::seconds(30));
  TempFile deep("deep.yml.gz", gzipped("%YAML:1.0\ndigiteyes_templates: 1\nlevels:\n   -" + std::string(40000, '-') + "\n"));
  EXPECT_EQ(messageOf([&] { loadTemplates(deep.path.string()); }),
            deep.path.string() + ": line 4: collections nested more than 64 levels deep (every '- ', ':' and bracket counts, in quotes and comments too)");
  TempFile plain("plain.yml.gz", "%YAML:1.0\ndigiteyes_templates: 1\n");
  EXPECT_EQ(messageOf([&] { loadTemplates(plain.path.string()); }),
            plain.path.string() + ": not a gzip file, or a damaged one");
  std::string cut = gzipped("%YAML:1.0\ndigiteyes_templates: 1\n");
  TempFile truncated("cut.yml.gz", cut.substr(0, cut.size() - 6));
  EXPECT_EQ(messageOf([&] { loadTemplates(truncated.path.string()); }),
            truncated.path.string() + ": not a gzip file, or a damaged one");
}

// Sampling far outside the grid (a state gone wild, a tiny texel) converted an
// enormous or NaN coordinate to int.
TEST(LoaderMessages, TemplateSampleFarOutsideIsFalse) {
  LinkTemplate t;
  t.texel_mm = 1e-300;
  t.value = cv::Mat(4, 4, CV_32F, cv::Scalar(1));
  t.valid = cv::Mat(4, 4, CV_8U, cv::Scalar(1));
  float v = 0;
  Eigen::Vector2d g;
  EXPECT_FALSE(t.sample({1e9, -1e9}, v, &g));
  EXPECT_FALSE(t.sample({std::nan(""), 0}, v, &g));
  t.texel_mm = 1;
  EXPECT_TRUE(t.sample({1.5, 1.5}, v, &g));
  EXPECT_FLOAT_EQ(v, 1.f);
}
