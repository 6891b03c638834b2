#include "ui/text.hpp"

#include <algorithm>

#include <opencv2/imgproc.hpp>

namespace digiteyes::ui {

namespace {
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kScale = 0.40;
constexpr int kThickness = 1;
constexpr int kColumns = 16;
constexpr int kFloatsPerVertex = 8;
}  // namespace

TextRenderer::TextRenderer() : program_("text.vert", "text.frag") {
  int ascent = 0, descent = 0, widest = 0;
  for (int c = 32; c < 127; ++c) {
    int base = 0;
    cv::Size s = cv::getTextSize(std::string(1, char(c)), kFont, kScale, kThickness, &base);
    ascent = std::max(ascent, s.height);
    descent = std::max(descent, base);
    widest = std::max(widest, s.width);
    glyphs_[c].advance = std::max(s.width, 3);
  }
  cell_w_ = widest + 4;
  cell_h_ = ascent + descent + 5;
  const int rows = (127 - 32 + kColumns - 1) / kColumns;
  atlas_size_ = cv::Size(cell_w_ * kColumns, cell_h_ * rows);
  cv::Mat atlas(atlas_size_, CV_8UC1, cv::Scalar(0));
  for (int c = 32; c < 127; ++c) {
    const int i = c - 32;
    Glyph& g = glyphs_[c];
    g.x = (i % kColumns) * cell_w_;
    g.y = (i / kColumns) * cell_h_;
    cv::putText(atlas, std::string(1, char(c)), cv::Point(g.x + 1, g.y + 2 + ascent), kFont, kScale,
                cv::Scalar(255), kThickness, cv::LINE_AA);
  }
  glBindTexture(GL_TEXTURE_2D, texture_.id());
  glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
  glPixelStorei(GL_UNPACK_ROW_LENGTH, 0);
  glTexImage2D(GL_TEXTURE_2D, 0, GL_R8, atlas.cols, atlas.rows, 0, GL_RED, GL_UNSIGNED_BYTE,
               atlas.data);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);

  glBindVertexArray(vao_.id());
  glBindBuffer(GL_ARRAY_BUFFER, vbo_.id());
  const GLsizei stride = kFloatsPerVertex * sizeof(float);
  glEnableVertexAttribArray(0);
  glVertexAttribPointer(0, 2, GL_FLOAT, GL_FALSE, stride, nullptr);
  glEnableVertexAttribArray(1);
  glVertexAttribPointer(1, 2, GL_FLOAT, GL_FALSE, stride,
                        reinterpret_cast<void*>(2 * sizeof(float)));
  glEnableVertexAttribArray(2);
  glVertexAttribPointer(2, 4, GL_FLOAT, GL_FALSE, stride,
                        reinterpret_cast<void*>(4 * sizeof(float)));
  glBindVertexArray(0);
}

float TextRenderer::width(const std::string& text) const {
  float w = 0;
  for (unsigned char c : text) w += glyphs_[c >= 32 && c < 127 ? c : '?'].advance;
  return w;
}

float TextRenderer::add(float x, float y, const std::string& text, const cv::Vec4f& rgba) {
  for (unsigned char ch : text) {
    const Glyph& g = glyphs_[ch >= 32 && ch < 127 ? ch : '?'];
    if (ch != ' ') {
      const float x0 = x - 1, y0 = y, x1 = x0 + cell_w_, y1 = y0 + cell_h_;
      const float s0 = float(g.x), t0 = float(g.y), s1 = s0 + cell_w_, t1 = t0 + cell_h_;
      const float quad[6][4] = {{x0, y0, s0, t0}, {x1, y0, s1, t0}, {x1, y1, s1, t1},
                                {x0, y0, s0, t0}, {x1, y1, s1, t1}, {x0, y1, s0, t1}};
      for (const auto& v : quad) {
        vertices_.insert(vertices_.end(),
                         {v[0], v[1], v[2], v[3], rgba[0], rgba[1], rgba[2], rgba[3]});
      }
    }
    x += g.advance;
  }
  return x;
}

void TextRenderer::draw(const float to_ndc[9]) {
  if (vertices_.empty()) return;
  program_.use();
  glUniformMatrix3fv(program_.uniform("u_to_ndc"), 1, GL_FALSE, to_ndc);
  glUniform2f(program_.uniform("u_atlas_size"), float(atlas_size_.width),
              float(atlas_size_.height));
  glUniform1i(program_.uniform("u_atlas"), 0);
  glActiveTexture(GL_TEXTURE0);
  glBindTexture(GL_TEXTURE_2D, texture_.id());
  glBindVertexArray(vao_.id());
  glBindBuffer(GL_ARRAY_BUFFER, vbo_.id());
  glBufferData(GL_ARRAY_BUFFER, GLsizeiptr(vertices_.size() * sizeof(float)), vertices_.data(),
               GL_STREAM_DRAW);
  glDrawArrays(GL_TRIANGLES, 0, GLsizei(vertices_.size() / kFloatsPerVertex));
  glBindVertexArray(0);
  vertices_.clear();
}

}  // namespace digiteyes::ui
