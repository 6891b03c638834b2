#include "core/templates.hpp"

#include <cmath>

#include "core/error.hpp"

namespace digiteyes {

bool LinkTemplate::sample(const Eigen::Vector2d& s, float& v, Eigen::Vector2d* grad) const {
  const double fx = (s.x() - origin_uv.x()) / texel_mm;
  const double fy = (s.y() - origin_uv.y()) / texel_mm;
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
  const std::string tmp = path + ".part";
  {
    cv::FileStorage fs(tmp, cv::FileStorage::WRITE);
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
  if (std::rename(tmp.c_str(), path.c_str()) != 0) throw InputError(path + ": cannot write template file");
}

TemplateSet loadTemplates(const std::string& path) {
  TemplateSet t;
  try {
    cv::FileStorage fs(path, cv::FileStorage::READ);
    if (!fs.isOpened()) throw InputError(path + ": cannot open template file");
    if (fs["digiteyes_templates"].empty()) throw InputError(path + ": not a digiteyes template file");
    fs["model"] >> t.model_name;
    t.image_width = static_cast<int>(fs["image_width"]);
    t.image_height = static_cast<int>(fs["image_height"]);
    cv::FileNode levels = fs["levels"];
    if (!levels.isSeq() || levels.size() == 0) throw InputError(path + ": levels: missing or empty");
    for (size_t l = 0; l < levels.size(); ++l) {
      TemplateLevel lv;
      levels[static_cast<int>(l)]["background"] >> lv.background;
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
          n["value"] >> v.value;
          n["valid"] >> v.valid;
          const std::string where = path + ": levels[" + std::to_string(l) + "].links[" + std::to_string(j) + "]";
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
  }
  return t;
}

}  // namespace digiteyes
