#include "ui/text.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include <opencv2/imgproc.hpp>

namespace digiteyes::ui {

namespace {
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kScale = 0.40;
constexpr int kThickness = 1;
constexpr int kColumns = 16;
constexpr int kFloatsPerVertex = 8;
// Glyph advances and the cell height of the font, as the atlas uses them.
struct FontMetrics {
  std::array<int, 128> advance{};
  int ascent = 0, descent = 0, widest = 0;
};
const FontMetrics& metrics() {
  static const FontMetrics m = [] {
    FontMetrics f;
    for (int c = 32; c < 127; ++c) {
      int base = 0;
      cv::Size s = cv::getTextSize(std::string(1, char(c)), kFont, kScale, kThickness, &base);
      f.ascent = std::max(f.ascent, s.height);
      f.descent = std::max(f.descent, base);
      f.widest = std::max(f.widest, s.width);
      f.advance[c] = std::max(s.width, 3);
    }
    return f;
  }();
  return m;
}

}  // namespace

float hudTextWidth(const std::string& text) {
  const FontMetrics& m = metrics();
  float w = 0;
  for (unsigned char c : text) w += float(m.advance[c >= 32 && c < 127 ? c : '?']);
  return w;
}

float hudLineHeight() { return float(metrics().ascent + metrics().descent + 5); }

int hudBarPx(int lines) {
  return std::max(kTopBarPx, int(std::ceil(float(lines) * hudLineHeight())) + 4);
}

std::vector<HudLine> wrapHudLines(const std::vector<HudLine>& lines, float max_w) {
  std::vector<HudLine> out;
  for (const auto& l : lines) {
    std::string rest = l.text;
    while (!rest.empty()) {
      if (hudTextWidth(rest) <= max_w) {
        out.push_back({rest, l.rgba});
        break;
      }
      // The last " | " that fits, else the last space that fits, else half.
      size_t bar = std::string::npos, space = std::string::npos;
      for (size_t i = rest.size(); i-- > 1;) {
        if (rest[i] != ' ' || hudTextWidth(rest.substr(0, i)) > max_w) continue;
        if (space == std::string::npos) space = i;
        if (rest.compare(i, 3, " | ") == 0) {
          bar = i;
          break;
        }
      }
      size_t cut = bar != std::string::npos ? bar : space;
      if (cut == std::string::npos || cut == 0) cut = std::max<size_t>(1, rest.size() / 2);
      out.push_back({rest.substr(0, cut), l.rgba});
      size_t next = cut;
      while (next < rest.size() && (rest[next] == ' ' || rest[next] == '|')) ++next;
      rest = rest.substr(next);
    }
  }
  return out;
}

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

float TextRenderer::width(const std::string& text) const { return hudTextWidth(text); }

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
