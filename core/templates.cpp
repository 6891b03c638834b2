#include "core/templates.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <new>
#include <string>

#include <libdeflate.h>

#include "core/error.hpp"
#include "core/output_file.hpp"
#include "core/yaml_util.hpp"

namespace digiteyes {

namespace {

// The text of a gzip file (what OpenCV writes for a ".gz" name), so that it
// is checked (checkYamlShape) before OpenCV parses it as any other file is.
std::string gunzipFile(const std::string& path) {
  const std::string packed = readTextFile(path);
  constexpr size_t kMaxText = size_t{1} << 30;
  // The trailer's last 4 bytes: the text's size modulo 2^32, a first guess.
  size_t guess = 1 << 16;
  if (packed.size() >= 18) {
    const auto* t = reinterpret_cast<const unsigned char*>(packed.data() + packed.size() - 4);
    guess = std::max<size_t>(guess, t[0] | (t[1] << 8) | (t[2] << 16) | (uint32_t{t[3]} << 24));
  }
  guess = std::min(guess, packed.size() * 1100);  // deflate packs 1032:1 at most: a lying trailer allocates no more

  const std::unique_ptr<libdeflate_decompressor, decltype(&libdeflate_free_decompressor)> d(
      libdeflate_alloc_decompressor(), &libdeflate_free_decompressor);
  if (!d) throw std::bad_alloc();
  std::string text;
  for (size_t cap = std::min(guess, kMaxText);; cap = std::min(2 * cap, kMaxText)) {
    text.resize(cap);
    size_t n = 0;
    const libdeflate_result r = libdeflate_gzip_decompress(d.get(), packed.data(), packed.size(), text.data(), cap, &n);
    if (r == LIBDEFLATE_SUCCESS) {
      text.resize(n);
      break;
    }
    if (r != LIBDEFLATE_INSUFFICIENT_SPACE || cap == kMaxText)
      throw InputError(path + (r == LIBDEFLATE_INSUFFICIENT_SPACE ? ": unpacks to more than 1 GiB"
                                                                  : ": not a gzip file, or a damaged one"));
  }
  return text;
}

}  // namespace

bool LinkTemplate::sample(const Eigen::Vector2d& s, float& v, Eigen::Vector2d* grad) const {
  const double fx = (s.x() - origin_uv.x()) / texel_mm;
  const double fy = (s.y() - origin_uv.y()) / texel_mm;
  // In doubles first: far outside (or NaN) the int conversion below is undefined.
  if (!(fx >= 0 && fy >= 0 && fx < value.cols && fy < value.rows)) return false;
  const int x0 = static_cast<int>(std::floor(fx)), y0 = static_cast<int>(std::floor(fy));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= value.cols || y0 + 1 >= value.rows) return false;
  const float* r0 = value.ptr<float>(y0) + x0;
  const float* r1 = value.ptr<float>(y0 + 1) + x0;
  const double ax = fx - x0, ay = fy - y0;
  const double top = r0[0] + ax * (r0[1] - r0[0]);
  const double bot = r1[0] + ax * (r1[1] - r1[0]);
  v = static_cast<float>(top + ay * (bot - top));
  if (grad) {
    grad->x() = ((r0[1] - r0[0]) * (1 - ay) + (r1[1] - r1[0]) * ay) / texel_mm;
    grad->y() = (bot - top) / texel_mm;
  }
  return true;
}

int TemplateSet::bestView(int level, int link, const Eigen::Vector3d& d) const {
  const auto& views = levels[level].views[link];
  int best = 0;
  double best_dot = -2;
  for (size_t i = 0; i < views.size(); ++i) {
    double dot = views[i].view_dir_link.normalized().dot(d.normalized());
    if (dot > best_dot) best_dot = dot, best = static_cast<int>(i);
  }
  return best;
}

void saveTemplates(const TemplateSet& t, const std::string& path) {
  OutputFile out(path);  // never a half-written file, never renamed over a device (core/output_file)
  {
    cv::FileStorage fs(out.path(), cv::FileStorage::WRITE);
    if (!fs.isOpened()) throw InputError(path + ": cannot write template file");
    fs << "digiteyes_templates" << 1 << "model" << t.model_name << "image_width" << t.image_width
       << "image_height" << t.image_height << "levels" << "[";
    for (const auto& lv : t.levels) {
      fs << "{" << "background" << lv.background << "links" << "[";
      for (const auto& views : lv.views) {
        fs << "[";
        for (const auto& v : views)
          fs << "{" << "link" << v.link << "texel_mm" << v.texel_mm << "origin_u" << v.origin_uv.x()
             << "origin_v" << v.origin_uv.y() << "view" << std::vector<double>{v.view_dir_link.x(), v.view_dir_link.y(), v.view_dir_link.z()}
             << "value" << v.value << "valid" << v.valid << "}";
        fs << "]";
      }
      fs << "]" << "}";
    }
    fs << "]";
  }
  out.commit();
}

TemplateSet loadTemplates(const std::string& path) {
  TemplateSet t;
  try {
    // The text (unpacked when the name ends in ".gz") is checked before OpenCV
    // parses it (checkYamlShape) and parsed as YAML only: OpenCV would
    // otherwise pick its XML or JSON parser from the content.
    cv::FileStorage fs;
    const bool packed = path.size() > 3 && path.compare(path.size() - 3, 3, ".gz") == 0;
    const std::string text = packed ? gunzipFile(path) : readTextFile(path);
    if (text.rfind("%YAML", 0) != 0)
      throw InputError(path + ": not a digiteyes template file (expected the YAML that --templates-out writes)");
    checkYamlShape(text, path);
    fs.open(text, cv::FileStorage::READ | cv::FileStorage::MEMORY | cv::FileStorage::FORMAT_YAML);
    if (!fs.isOpened()) throw InputError(path + ": cannot open template file");
    if (fs["digiteyes_templates"].empty()) throw InputError(path + ": not a digiteyes template file");
    fs["model"] >> t.model_name;
    t.image_width = static_cast<int>(fs["image_width"]);
    t.image_height = static_cast<int>(fs["image_height"]);
    cv::FileNode levels = fs["levels"];
    if (!levels.isSeq() || levels.size() == 0) throw InputError(path + ": levels: missing or empty");
    for (size_t l = 0; l < levels.size(); ++l) {
      TemplateLevel lv;
      lv.background = readMatrix(levels[static_cast<int>(l)]["background"],
                                 path + ": levels[" + std::to_string(l) + "].background");
      if (!lv.background.empty() && lv.background.type() != CV_32F)
        throw InputError(path + ": levels[" + std::to_string(l) + "].background: expected a CV_32F image");
      cv::FileNode links = levels[static_cast<int>(l)]["links"];
      if (!links.isSeq()) throw InputError(path + ": levels[" + std::to_string(l) + "].links: missing");
      for (size_t j = 0; j < links.size(); ++j) {
        std::vector<LinkTemplate> views;
        cv::FileNode vs = links[static_cast<int>(j)];
        for (size_t k = 0; k < vs.size(); ++k) {
          cv::FileNode n = vs[static_cast<int>(k)];
          LinkTemplate v;
          v.link = static_cast<int>(n["link"]);
          v.texel_mm = static_cast<double>(n["texel_mm"]);
          v.origin_uv = {static_cast<double>(n["origin_u"]), static_cast<double>(n["origin_v"])};
          std::vector<double> d;
          n["view"] >> d;
          if (d.size() == 3) v.view_dir_link = {d[0], d[1], d[2]};
          if (!v.origin_uv.allFinite() || !v.view_dir_link.allFinite() || v.view_dir_link.norm() < 1e-9)
            throw InputError(path + ": levels[" + std::to_string(l) + "].links[" + std::to_string(j) +
                             "]: origin_u, origin_v and view must be finite (view not zero)");
          const std::string where = path + ": levels[" + std::to_string(l) + "].links[" + std::to_string(j) + "]";
          v.value = readMatrix(n["value"], where + ".value");
          v.valid = readMatrix(n["valid"], where + ".valid");
          if (v.value.type() != CV_32F || v.valid.type() != CV_8U || v.value.size() != v.valid.size() ||
              v.value.rows < 2 || v.value.cols < 2)
            throw InputError(where + ": value/valid must be matching CV_32F/CV_8U images of at least 2x2");
          if (!(v.texel_mm > 0) || !std::isfinite(v.texel_mm)) throw InputError(where + ": texel_mm must be positive");
          if (v.link != static_cast<int>(j)) throw InputError(where + ": link index mismatch");
          if (cv::checkRange(v.value) == false) throw InputError(where + ": value has non-finite numbers");
          views.push_back(std::move(v));
        }
        if (views.empty()) throw InputError(path + ": link " + std::to_string(j) + " has no template view");
        lv.views.push_back(std::move(views));
      }
      t.levels.push_back(std::move(lv));
    }
  } catch (const cv::Exception& e) {
    throw InputError(path + ": unreadable template file (" + e.err + ")");
  } catch (const InputError&) {
    throw;
  } catch (const std::exception& e) {  // OpenCV's parser also throws std::length_error, bad_alloc
    throw InputError(path + ": unreadable template file (" + e.what() + ")");
  }
  return t;
}

void checkTemplatesFit(const TemplateSet& t, int num_links, int width, int height, int levels,
                       const std::string& origin) {
  const std::string o = origin + ": ";
  if (t.image_width != width || t.image_height != height)
    throw InputError(o + "templates were captured at " + std::to_string(t.image_width) + "x" +
                     std::to_string(t.image_height) + ", the camera is " + std::to_string(width) + "x" +
                     std::to_string(height));
  if (static_cast<int>(t.levels.size()) < levels)
    throw InputError(o + "templates have " + std::to_string(t.levels.size()) + " pyramid level(s), the tracker uses " +
                     std::to_string(levels) + " (--pyramid)");
  int w = width, h = height;  // cv::pyrDown's sizes, level by level
  for (int l = 0; l < levels; ++l) {
    const TemplateLevel& lv = t.levels[l];
    if (static_cast<int>(lv.views.size()) != num_links)
      throw InputError(o + "templates for " + std::to_string(lv.views.size()) + " links, the model has " +
                       std::to_string(num_links) + " (another model?)");
    if (!lv.background.empty() && (lv.background.cols != w || lv.background.rows != h))
      throw InputError(o + "levels[" + std::to_string(l) + "].background: " + std::to_string(lv.background.cols) +
                       "x" + std::to_string(lv.background.rows) + ", expected " + std::to_string(w) + "x" +
                       std::to_string(h));
    w = (w + 1) / 2;
    h = (h + 1) / 2;
  }
}

}  // namespace digiteyes
