// `digiteyes live` refusals that come before its window opens (so they need
// no display): exit status 2 and one line naming the problem.
#include <algorithm>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "tests/test_util.hpp"

using digiteyes::test::bin;
using digiteyes::test::run;

namespace {

bool haveLive() {
  std::string out;
  return run(bin() + " live --help", &out) == 0;
}

}  // namespace

// --record into a folder that cannot be made or written: said at the start,
// with the folder's name, before the window (today's DISPLAY or none); not a
// tracker thread that dies silently once tracking starts.
TEST(LiveCli, UnwritableRecordFolderExitsTwoBeforeTheWindow) {
  if (!haveLive()) GTEST_SKIP() << "built without the ui (no live command)";
  for (const std::string dir : {"/proc/digiteyes-no-such/rec", "/proc/self/rec"}) {
    std::string out;
    const int st = run("DISPLAY= WAYLAND_DISPLAY= " + bin() +
                           " live --source synth:seed-curl --detector off --record " + dir,
                       &out);
    EXPECT_EQ(st, 2) << out;
    EXPECT_NE(out.find("--record " + dir), std::string::npos) << out;
    EXPECT_EQ(out.find("cannot open the live view"), std::string::npos) << out;
    // One message line (after the line naming the source).
    EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 2) << out;
    EXPECT_FALSE(std::filesystem::exists(dir));
  }
  // A file where the folder should be: refused as before, now before the window too.
  const std::string file = testing::TempDir() + "/live-record-file";
  std::ofstream(file) << "x";
  std::string out;
  EXPECT_EQ(run("DISPLAY= WAYLAND_DISPLAY= " + bin() + " live --source synth:seed-curl --detector off --record " +
                    file,
                &out),
            2)
      << out;
  EXPECT_NE(out.find("exists and is not an empty folder"), std::string::npos) << out;
}

// --fps like `track`'s: a negative rate is refused.
TEST(LiveCli, NegativeFpsIsRefused) {
  if (!haveLive()) GTEST_SKIP() << "built without the ui (no live command)";
  std::string out;
  EXPECT_EQ(run("DISPLAY= " + bin() + " live --source synth:seed-curl --fps=-3", &out), 2) << out;
  EXPECT_NE(out.find("--fps"), std::string::npos) << out;
}
