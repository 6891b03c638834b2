// HUD text: a glyph atlas of printable ASCII rasterised once at start-up
// (OpenCV's Hershey simplex font, anti-aliased), drawn as one textured quad
// per glyph by the text shader. Thread: main, with the view's context current.
#pragma once

#include <array>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "ui/gl.hpp"
#include "ui/scene.hpp"

namespace digiteyes::ui {

// The HUD font's measures without a GL context (the app sizes the bars with
// them before the window opens): a line's width and the line height, in
// framebuffer pixels, as TextRenderer draws them.
float hudTextWidth(const std::string& text);
float hudLineHeight();
// Lines wider than `max_width` wrapped at " | " (else at a space, else cut).
std::vector<HudLine> wrapHudLines(const std::vector<HudLine>& lines, float max_width);
// A top bar's height that holds `lines` HUD lines.
int hudBarPx(int lines);

class TextRenderer {
 public:
  TextRenderer();  // builds the atlas and its texture; needs a current context
  // Queues `text` with its top-left corner at (x, y) framebuffer pixels.
  // Returns the x after the last glyph.
  float add(float x, float y, const std::string& text, const cv::Vec4f& rgba);
  float width(const std::string& text) const;
  float lineHeight() const { return float(cell_h_); }
  // Draws and clears the queue; `to_ndc` maps framebuffer pixels to NDC.
  void draw(const float to_ndc[9]);

 private:
  struct Glyph {
    int x = 0, y = 0;  // cell's top-left in the atlas
    int advance = 0;
  };
  std::array<Glyph, 128> glyphs_{};
  int cell_w_ = 0, cell_h_ = 0;
  cv::Size atlas_size_;
  GlProgram program_;
  GlName texture_{GlName::Kind::Texture};
  GlName vao_{GlName::Kind::VertexArray};
  GlName vbo_{GlName::Kind::Buffer};
  std::vector<float> vertices_;  // x y s t r g b a
};

}  // namespace digiteyes::ui
