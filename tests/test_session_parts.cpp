// core/session's parts that are pure functions: the detector wait of a camera.
#include <gtest/gtest.h>

#include <limits>

#include "core/session/session_parts.hpp"

using digiteyes::session::cycleWaitBudgetMs;

// A camera's turn frame waits for its detection at most N (p - t) - 2 ms: the
// N frames of a cycle then fit the N periods in which the camera delivers
// them. asl-hand as a camera (25 frames/s, the tracker about 13 ms a frame):
// 52 ms at the default N = 2, where p - t - 2 (the rule before) gave 25, less
// than the full landmark network's detection takes on 2 cores.
TEST(CameraWait, ATurnMayWaitWhatTheCycleLeaves) {
  EXPECT_EQ(cycleWaitBudgetMs(40, 13, 2), 52);
  EXPECT_EQ(cycleWaitBudgetMs(40, 13, 1), 25);  // every frame a turn: the frame period's rest
  EXPECT_EQ(cycleWaitBudgetMs(40, 13, 4), 106);
  EXPECT_EQ(cycleWaitBudgetMs(33.3, 10, 2), 44);
  // The tracker slower than the camera: no wait at all (it already drops frames).
  EXPECT_EQ(cycleWaitBudgetMs(40, 45, 2), 0);
  EXPECT_EQ(cycleWaitBudgetMs(40, 39.5, 2), 0);
  // Bounded: a slow source waits at most a second; nonsense never waits.
  EXPECT_EQ(cycleWaitBudgetMs(2000, 10, 2), 1000);
  EXPECT_EQ(cycleWaitBudgetMs(std::numeric_limits<double>::quiet_NaN(), 10, 2), 0);
  EXPECT_EQ(cycleWaitBudgetMs(40, std::numeric_limits<double>::infinity(), 2), 0);
  EXPECT_EQ(cycleWaitBudgetMs(40, 13, 0), 25);  // no turns: as N = 1
}
