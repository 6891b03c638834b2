// Link templates (method.md §2): per link and pyramid level, a LoG-filtered
// image on the link's template plane, sampled on a grid of `texel_mm`, with a
// validity mask (texels hidden at capture time are unknown). Several views
// per link: the one captured nearest the current viewing direction is used.
// Captured from a frame at a known state; saved to and loaded from disk.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace digiteyes {

struct LinkTemplate {
  int link = -1;
  double texel_mm = 1.0;
  Eigen::Vector2d origin_uv{0, 0};   // (u, v) of texel (0, 0)'s centre
  cv::Mat value;                      // CV_32F
  cv::Mat valid;                      // CV_8U, 1 = captured, 0 = filled in
  Eigen::Vector3d view_dir_link{0, 0, 1};  // camera-to-link direction at capture, link frame

  // Bilinear sample at s; grad = exact derivative of the bilinear interpolant
  // (per mm). Returns false outside the grid. Texels unknown at capture hold
  // values filled in from their captured neighbours, so E stays continuous.
  bool sample(const Eigen::Vector2d& s, float& v, Eigen::Vector2d* grad) const;
};

struct TemplateLevel {
  std::vector<std::vector<LinkTemplate>> views;  // [link][view]
  cv::Mat background;                            // optional LoG background (level image size)
};

struct TemplateSet {
  std::string model_name;
  int image_width = 0, image_height = 0;
  std::vector<TemplateLevel> levels;  // level 0 = full resolution
  bool empty() const { return levels.empty(); }
  // Index of the view of `link` at `level` nearest to the viewing direction.
  int bestView(int level, int link, const Eigen::Vector3d& view_dir_link) const;
};

// Writes/reads a template set (OpenCV FileStorage, .yml.gz or .yml). Load
// errors throw InputError naming the file and what is wrong.
void saveTemplates(const TemplateSet& t, const std::string& path);
TemplateSet loadTemplates(const std::string& path);
// What loadTemplates cannot know: that the set fits the tracker it is given
// to (a link count, the camera's image size, at least `levels` pyramid levels,
// backgrounds of each level's size). Throws InputError naming `origin`.
void checkTemplatesFit(const TemplateSet& t, int num_links, int width, int height, int levels,
                       const std::string& origin);

}  // namespace digiteyes
