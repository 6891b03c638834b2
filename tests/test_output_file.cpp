// Whole-file writers (core/output_file, issue 21): a regular file is replaced
// atomically, a symbolic link is followed, a device or FIFO is written in place
// and stays what it was, every failure is an InputError and leaves no
// temporary. Also through the executable (`eval --json`) and with a character
// device made by mknod (as root; skipped with the reason otherwise).
#include <fcntl.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <future>
#include <set>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"
#include "core/output_file.hpp"
#include "tests/test_util.hpp"

namespace fs = std::filesystem;
using digiteyes::InputError;
using digiteyes::OutputFile;
using digiteyes::writeImageFile;
using digiteyes::writeOutputFile;

namespace {

fs::path freshDir(const std::string& name) {
  fs::path d = fs::path(testing::TempDir()) / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::string readAll(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// Names in `dir` other than `keep`: a leftover temporary shows here.
std::vector<std::string> others(const fs::path& dir, const std::set<std::string>& keep) {
  std::vector<std::string> v;
  for (const auto& e : fs::directory_iterator(dir))
    if (!keep.count(e.path().filename().string())) v.push_back(e.path().filename().string());
  return v;
}

std::string messageOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

// Reads a FIFO to its end on another thread.
std::future<std::string> readFifo(const fs::path& p) {
  return std::async(std::launch::async, [p] { return readAll(p); });
}

}  // namespace

TEST(OutputFile, RegularFileReplacedWholeAndNoTemporaryLeft) {
  const fs::path d = freshDir("of_regular");
  const fs::path f = d / "a.json";
  writeOutputFile(f.string(), "first\n");
  EXPECT_EQ(readAll(f), "first\n");
  std::ofstream(d / "hard.txt") << "x";
  writeOutputFile(f.string(), "second\n");
  EXPECT_EQ(readAll(f), "second\n");
  EXPECT_TRUE(fs::is_regular_file(f));
  EXPECT_TRUE(others(d, {"a.json", "hard.txt"}).empty());
}

TEST(OutputFile, SymlinkIsFollowedAndStaysALink) {
  const fs::path d = freshDir("of_link");
  std::ofstream(d / "target.json") << "old";
  fs::create_symlink("target.json", d / "link.json");
  writeOutputFile((d / "link.json").string(), "new");
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(d / "link.json")));
  EXPECT_EQ(readAll(d / "target.json"), "new");
  // A dangling link creates its target.
  fs::create_symlink("made.json", d / "dangling.json");
  writeOutputFile((d / "dangling.json").string(), "made");
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(d / "dangling.json")));
  EXPECT_EQ(readAll(d / "made.json"), "made");
}

TEST(OutputFile, FifoIsWrittenInPlaceAndStaysAFifo) {
  const fs::path d = freshDir("of_fifo");
  const fs::path p = d / "pipe";
  ASSERT_EQ(::mkfifo(p.c_str(), 0600), 0);
  auto got = readFifo(p);
  // The reader opens the FIFO on its thread; the writer fails (ENXIO) until it has.
  std::string err = "not yet";
  for (int i = 0; i < 200 && !err.empty(); ++i) {
    err = messageOf([&] { writeOutputFile(p.string(), "{\"a\": 1}\n"); });
    if (!err.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(err, "");
  ASSERT_EQ(got.wait_for(std::chrono::seconds(10)), std::future_status::ready);
  EXPECT_EQ(got.get(), "{\"a\": 1}\n");
  struct stat st;
  ASSERT_EQ(::lstat(p.c_str(), &st), 0);
  EXPECT_TRUE(S_ISFIFO(st.st_mode));
  EXPECT_TRUE(others(d, {"pipe"}).empty());
}

TEST(OutputFile, FifoWithoutReaderIsAnErrorNotAHang) {
  const fs::path d = freshDir("of_fifo_noreader");
  const fs::path p = d / "pipe";
  ASSERT_EQ(::mkfifo(p.c_str(), 0600), 0);
  const auto t0 = std::chrono::steady_clock::now();
  const std::string err = messageOf([&] { writeOutputFile(p.string(), "x"); });
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(5));
  EXPECT_NE(err.find("pipe: cannot open for writing: nothing is reading it"), std::string::npos) << err;
}

TEST(OutputFile, CharacterDeviceIsNeverRenamedOver) {
  if (::geteuid() != 0) GTEST_SKIP() << "mknod of a character device needs root";
  const fs::path d = freshDir("of_chardev");
  const fs::path null = d / "null", full = d / "full";
  // The kernel's /dev/null (1, 3) and /dev/full (1, 7), made here.
  ASSERT_EQ(::mknod(null.c_str(), S_IFCHR | 0666, makedev(1, 3)), 0) << std::strerror(errno);
  ASSERT_EQ(::mknod(full.c_str(), S_IFCHR | 0666, makedev(1, 7)), 0) << std::strerror(errno);
  writeOutputFile(null.string(), "{}\n");
  const std::string err = messageOf([&] { writeOutputFile(full.string(), "{}\n"); });
  EXPECT_NE(err.find("full: write failed: No space left on device"), std::string::npos) << err;
  for (const auto& p : {null, full}) {
    struct stat st;
    ASSERT_EQ(::lstat(p.c_str(), &st), 0);
    EXPECT_TRUE(S_ISCHR(st.st_mode)) << p << " is no longer a character device";
  }
  EXPECT_TRUE(others(d, {"null", "full"}).empty());
}

TEST(OutputFile, FailuresNameThePathAndLeaveNothing) {
  const fs::path d = freshDir("of_fail");
  EXPECT_NE(messageOf([&] { writeOutputFile((d / "no/such/x.json").string(), "x"); }).find("does not exist"),
            std::string::npos);
  fs::create_directories(d / "sub");
  EXPECT_NE(messageOf([&] { writeOutputFile((d / "sub").string(), "x"); }).find("is a folder"), std::string::npos);
  {
    OutputFile f((d / "never.yaml").string());
    std::ofstream(f.path()) << "half";
    EXPECT_EQ(fs::path(f.path()).extension(), ".yaml");  // writers that go by the extension
  }  // no commit: the temporary goes, the target never appears
  EXPECT_FALSE(fs::exists(d / "never.yaml"));
  EXPECT_TRUE(others(d, {"sub"}).empty());
  EXPECT_NE(messageOf([&] { writeImageFile((d / "x.xyz").string(), cv::Mat(4, 4, CV_8UC3)); }).find("'.xyz'"),
            std::string::npos);
  writeImageFile((d / "x.png").string(), cv::Mat(4, 4, CV_8UC3, cv::Scalar(1, 2, 3)));
  EXPECT_EQ(cv::imread((d / "x.png").string()).at<cv::Vec3b>(0, 0), cv::Vec3b(1, 2, 3));
}

// Through the executable: `eval --json` onto a FIFO with a reader (the reader
// gets the JSON) and, as root, onto a mknod'd /dev/full (exit 2, still a device).
TEST(OutputFile, EvalJsonOntoAFifoAndADevice) {
  using digiteyes::test::bin;
  using digiteyes::test::run;
  const fs::path d = freshDir("of_eval");
  std::string log;
  ASSERT_EQ(run(bin() + " synth --scenario seed-curl --frames 3 --out " + (d / "seq").string(), &log), 0) << log;
  const std::string truth = (d / "seq/truth.jsonl").string();
  const fs::path p = d / "pipe";
  ASSERT_EQ(::mkfifo(p.c_str(), 0600), 0);
  auto got = readFifo(p);
  std::this_thread::sleep_for(std::chrono::milliseconds(100));  // the reader is open (else: exit 2, below)
  EXPECT_EQ(run(bin() + " eval --truth " + truth + " --track " + truth + " --json " + p.string(), &log), 0) << log;
  ASSERT_EQ(got.wait_for(std::chrono::seconds(10)), std::future_status::ready);
  EXPECT_NE(got.get().find("\"dofs\""), std::string::npos);
  if (::geteuid() != 0) GTEST_SKIP() << "the mknod half needs root";
  const fs::path full = d / "full";
  ASSERT_EQ(::mknod(full.c_str(), S_IFCHR | 0666, makedev(1, 7)), 0);
  EXPECT_EQ(run(bin() + " eval --truth " + truth + " --track " + truth + " --json " + full.string(), &log), 2) << log;
  EXPECT_NE(log.find("full: write failed: No space left on device"), std::string::npos) << log;
  EXPECT_EQ(log.find("wrote"), std::string::npos) << log;
  struct stat st;
  ASSERT_EQ(::lstat(full.c_str(), &st), 0);
  EXPECT_TRUE(S_ISCHR(st.st_mode));
}
