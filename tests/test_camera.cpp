// Camera: projection and its Jacobian against central differences (with
// distortion), unprojection, OpenCV YAML round trip and bad files.
#include <fstream>

#include <gtest/gtest.h>

#include "core/camera.hpp"
#include "core/error.hpp"
#include "tests/test_util.hpp"

using namespace digiteyes;

TEST(Camera, ProjectionJacobianMatchesCentralDifferences) {
  Camera c = Camera::fromFov(70, 640, 480);
  c.k1 = -0.25; c.k2 = 0.08; c.p1 = 0.001; c.p2 = -0.002; c.k3 = -0.01;
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int i = 0; i < 200; ++i) {
    Eigen::Vector3d p(150 * u(rng), 120 * u(rng), 300 + 100 * u(rng));
    Eigen::Matrix<double, 2, 3> J;
    c.project(p, &J);
    for (int k = 0; k < 3; ++k) {
      Eigen::Vector3d d = Eigen::Vector3d::Zero();
      d[k] = 1e-5;
      Eigen::Vector2d num = (c.project(p + d) - c.project(p - d)) / 2e-5;
      EXPECT_LT((num - J.col(k)).norm(), 1e-5 * (1 + num.norm()));
    }
    Eigen::Vector3d ray = c.unproject(c.project(p));
    EXPECT_LT((ray - p / p.z()).norm(), 1e-7);
  }
}

TEST(Camera, PinholeProjectsOpticalAxisToPrincipalPoint) {
  Camera c = Camera::fromFov(90, 640, 480);
  EXPECT_NEAR(c.fx, 320, 1e-9);
  Eigen::Vector2d w = c.project(Eigen::Vector3d(0, 0, 100));
  EXPECT_NEAR(w.x(), c.cx, 1e-12);
  EXPECT_NEAR(c.project(Eigen::Vector3d(100, 0, 100)).x(), c.cx + 320, 1e-9);
  Camera h = c.scaled(0.5);
  EXPECT_EQ(h.width, 320);
  EXPECT_NEAR(h.project(Eigen::Vector3d(10, 20, 300)).x(), (c.project(Eigen::Vector3d(10, 20, 300)).x() + 0.5) * 0.5 - 0.5, 1e-9);
}

TEST(Camera, YamlRoundTrip) {
  Camera c = Camera::fromFov(60, 800, 600);
  c.k1 = 0.1; c.p2 = 0.003;
  std::string path = testing::TempDir() + "/cam.yaml";
  saveCamera(c, path);
  Camera r = loadCamera(path);
  EXPECT_DOUBLE_EQ(r.fx, c.fx);
  EXPECT_DOUBLE_EQ(r.cy, c.cy);
  EXPECT_DOUBLE_EQ(r.k1, 0.1);
  EXPECT_DOUBLE_EQ(r.p2, 0.003);
  EXPECT_EQ(r.width, 800);
  EXPECT_EQ(r.height, 600);
}

TEST(Camera, ShippedCalibrationFileLoads) {
  Camera c = loadCamera(test::data("camera-640x480.yaml"));
  EXPECT_EQ(c.width, 640);
  EXPECT_GT(c.fx, 100);
}

static std::string expectLoadError(const std::string& text) {
  std::string path = testing::TempDir() + "/bad_cam.yaml";
  std::ofstream(path) << text;
  try {
    loadCamera(path);
  } catch (const InputError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no error for:\n" << text;
  return "";
}

TEST(Camera, BadFilesNameTheFieldAndProblem) {
  std::string e = expectLoadError("%YAML:1.0\nimage_width: 640\nimage_height: 480\n");
  EXPECT_NE(e.find("camera_matrix: missing"), std::string::npos) << e;
  EXPECT_NE(e.find("bad_cam.yaml"), std::string::npos) << e;
  e = expectLoadError("%YAML:1.0\ncamera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\nimage_height: 480\n");
  EXPECT_NE(e.find("image_width: missing"), std::string::npos) << e;
  e = expectLoadError("%YAML:1.0\ncamera_matrix: [1, 2\n");
  EXPECT_NE(e.find("YAML syntax error"), std::string::npos) << e;
  try {
    loadCamera("/nonexistent/camera.yaml");
    ADD_FAILURE();
  } catch (const InputError& err) {
    EXPECT_NE(std::string(err.what()).find("/nonexistent/camera.yaml: cannot open"), std::string::npos);
  }
}
