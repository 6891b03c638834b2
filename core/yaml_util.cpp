#include "core/yaml_util.hpp"

#include <fstream>
#include <regex>
#include <sstream>

#include "core/error.hpp"

namespace digiteyes {

std::string readTextFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open file");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw InputError(path + ": read error");
  return ss.str();
}

cv::FileStorage openYamlText(const std::string& text, const std::string& origin) {
  bool has_header = text.rfind("%YAML", 0) == 0;
  std::string body = has_header ? text : "%YAML:1.0\n" + text;
  int line_shift = has_header ? 0 : 1;
  try {
    cv::FileStorage fs(body, cv::FileStorage::READ | cv::FileStorage::MEMORY |
                                 cv::FileStorage::FORMAT_YAML);
    if (!fs.isOpened()) throw InputError(origin + ": not a YAML file");
    if (fs.root().empty() || !fs.root().isMap())
      throw InputError(origin + ": expected a YAML mapping at the top level");
    return fs;
  } catch (const cv::Exception& e) {
    // OpenCV reports "...in function '<name>(LINE): <what>'"; keep line and what.
    std::smatch m;
    std::string msg = e.msg;
    static const std::regex re(R"(\((\d+)\): ([^']*))");
    if (std::regex_search(msg, m, re)) {
      int line = std::stoi(m[1]) - line_shift;
      throw InputError(origin + ": line " + std::to_string(line) + ": YAML syntax error: " +
                       m[2].str());
    }
    throw InputError(origin + ": YAML syntax error: " + e.err);
  }
}

cv::FileStorage openYamlFile(const std::string& path) {
  return openYamlText(readTextFile(path), path);
}

double readNumber(const cv::FileNode& node, const std::string& where) {
  if (node.empty() || node.isNone()) throw InputError(where + ": missing");
  if (!node.isReal() && !node.isInt()) throw InputError(where + ": expected a number");
  double v = node.real();
  if (!std::isfinite(v)) throw InputError(where + ": not a finite number");
  return v;
}

std::string readString(const cv::FileNode& node, const std::string& where) {
  if (node.empty() || node.isNone()) throw InputError(where + ": missing");
  if (!node.isString()) throw InputError(where + ": expected a string");
  return node.string();
}

std::vector<double> readNumbers(const cv::FileNode& node, const std::string& where,
                                size_t expected) {
  if (node.empty() || node.isNone()) throw InputError(where + ": missing");
  if (!node.isSeq()) throw InputError(where + ": expected a list of numbers");
  std::vector<double> out;
  for (size_t i = 0; i < node.size(); ++i)
    out.push_back(readNumber(node[static_cast<int>(i)], where + "[" + std::to_string(i) + "]"));
  if (expected && out.size() != expected)
    throw InputError(where + ": expected " + std::to_string(expected) + " numbers, got " +
                     std::to_string(out.size()));
  return out;
}

Eigen::Vector3d readVector3(const cv::FileNode& node, const std::string& where) {
  auto v = readNumbers(node, where, 3);
  return {v[0], v[1], v[2]};
}

}  // namespace digiteyes
