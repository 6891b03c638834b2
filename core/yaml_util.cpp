#include "core/yaml_util.hpp"

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string_view>
#include <utility>
#include <vector>

#include "core/error.hpp"
#include "core/std_regex.hpp"

namespace digiteyes {

std::string readTextFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open file");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw InputError(path + ": read error");
  return ss.str();
}

void checkYamlShape(const std::string& text, const std::string& origin) {
  // Found by tests/fuzz (inputs kept in tests/fuzz/regressions/model): after
  // the first document ends, OpenCV's top-level loop spins forever on a line
  // starting with '-', and each nested '[' or '{' is one recursion.
  // tests/fuzz/regressions/templates: so is each block level, and OpenCV
  // opens one per '-' entry and per ':' on a line ("- - - x", "-----",
  // "a: b: c: 1", "a:a:a:1"); 40000 of them overflowed the stack.
  //
  // Modelling where OpenCV's parser takes a quote or a '{' as one kept
  // failing (five crash inputs, the last a quote opening a line after
  // "X{---"), so the count is blind to them and over-estimates instead: every
  // '-' before a blank or another '-', every ':' and every '[' '{' counts,
  // in quotes and trailing comments too. A line's depth is the block depth of
  // the nearest less-indented line above it, plus its own entries and colons,
  // plus the deepest flow nesting reached on it (open brackets carry over
  // from the lines above). Real parameter files nest a dozen levels at most.
  constexpr int kMaxDepth = 64;
  bool content = false, flow_root_open = false, flow_root_closed = false;
  bool started = false;  // a "---" or content seen: no directive any more
  int depth = 0, line_no = 0;  // depth: flow brackets open
  std::vector<std::pair<size_t, int>> blocks;  // (indent, block depth after the line), indents increasing
  size_t start = 0;
  while (start <= text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    const std::string_view line(text.data() + start, end - start);
    ++line_no;
    start = end + 1;
    const auto at = [&](const std::string& what) {
      return InputError(origin + ": line " + std::to_string(line_no) + ": " + what);
    };
    const size_t first = line.find_first_not_of(" \t\r");
    if (first == std::string_view::npos || line[first] == '#') continue;
    // A '%' directive belongs before the document: after "---" OpenCV parses
    // the line as content (tests/fuzz/regressions/templates/
    // stack-overflow-directive-after-marker-c65f1a5.yml: "%YAML-----...", 41 KB
    // of dashes this check skipped, overflowed the stack).
    if (first == 0 && line[0] == '%') {
      if (started) throw at("a '%' directive after the document's start");
      continue;
    }
    const bool marker = line.substr(0, 3) == "---" || line.substr(0, 3) == "...";
    if (marker) {
      const size_t rest = line.find_first_not_of(" \t\r", 3);
      started = true;
      if (!content && line[0] == '-' && (rest == std::string_view::npos || line[rest] == '#')) continue;
      throw at("only one YAML document is supported (unexpected '" + std::string(line.substr(0, 3)) + "')");
    }
    if (!content && first != 0) throw at("the top-level mapping must start at column 0");
    // tests/fuzz/regressions/camera/tagged-top-level-after-marker.yaml: a tag
    // at the start of a top-level line after "---" ("---\n!a t:d\n20\n-")
    // sends OpenCV 4.6's parser into an endless loop. Tags belong to values
    // ("camera_matrix: !!opencv-matrix"), never to a top-level line.
    if (first == 0 && line[0] == '!') throw at("a tag at the start of a top-level line (tags go after a key)");
    if (flow_root_closed) throw at("text after the top-level collection");
    if (!content) flow_root_open = line[0] == '{' || line[0] == '[';
    content = true;
    started = true;
    int opened = 0;          // block levels this line opens
    int deepest_flow = depth;  // the most brackets open at any point of the line
    const auto blank = [&](size_t i) {
      return i >= line.size() || line[i] == ' ' || line[i] == '\t' || line[i] == '\r';
    };
    for (size_t i = first; i < line.size(); ++i) {
      const char c = line[i];
      if (flow_root_closed && !blank(i) && c != '#') {
        throw at("text after the top-level collection");
      } else if (flow_root_closed) {
        break;  // a comment after the top-level collection
      } else if (c == '-' && (blank(i + 1) || line[i + 1] == '-')) {
        ++opened;  // a block sequence entry (not a number's sign), wherever it is
      } else if (c == ':') {
        ++opened;  // a key: OpenCV takes "a:b:c:" as three nested keys
      } else if (c == '[' || c == '{') {
        deepest_flow = std::max(deepest_flow, ++depth);
      } else if ((c == ']' || c == '}') && depth > 0) {
        if (--depth == 0 && flow_root_open) flow_root_closed = true;
      }
      if (opened + deepest_flow > kMaxDepth) throw at("collections nested more than 64 levels deep (every '- ', ':' and bracket counts, in quotes and comments too)");
    }
    while (!blocks.empty() && blocks.back().first >= first) blocks.pop_back();
    const int block_depth = (blocks.empty() ? 0 : blocks.back().second) + opened;
    if (block_depth + deepest_flow > kMaxDepth) throw at("collections nested more than 64 levels deep (every '- ', ':' and bracket counts, in quotes and comments too)");
    blocks.emplace_back(first, block_depth);
  }
}

cv::FileStorage openYamlText(const std::string& text, const std::string& origin) {
  checkYamlShape(text, origin);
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
    // The number is OpenCV's line, but the message may quote the input, and
    // the input may hold any digits (tests/fuzz regression
    // stoi-huge-line-number-in-message): a number that is no line is left out.
    if (std::regex_search(msg, m, re) && m[1].length() <= 9) {
      const long line = std::stol(m[1].str()) - line_shift;
      if (line >= 1)
        throw InputError(origin + ": line " + std::to_string(line) + ": YAML syntax error: " + m[2].str());
    }
    throw InputError(origin + ": YAML syntax error: " + e.err);
  } catch (const InputError&) {
    throw;
  } catch (const std::exception& e) {
    // OpenCV's parser lets std::length_error escape on some malformed keys
    // (found by tests/fuzz; regression input kept in tests/fuzz/regressions/model).
    throw InputError(origin + ": YAML syntax error (" + e.what() + ")");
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

cv::Mat readMatrix(const cv::FileNode& node, const std::string& where) {
  cv::Mat m;
  if (node.empty() || node.isNone()) return m;
  if (!node.isMap()) throw InputError(where + ": expected an !!opencv-matrix (rows, cols, dt, data)");
  const cv::FileNode rows = node["rows"], cols = node["cols"], dt = node["dt"], data = node["data"];
  if (!rows.isInt() || !cols.isInt() || !dt.isString())
    throw InputError(where + ": expected an !!opencv-matrix with integer rows, cols and a dt string");
  const int64_t r = static_cast<int>(rows), c = static_cast<int>(cols);
  // dt is "<channels><type>", e.g. "f" or "3d".
  const std::string type = dt.string();
  const int64_t channels = type.empty() || !std::isdigit(static_cast<unsigned char>(type[0])) ? 1 : std::atoi(type.c_str());
  if (r < 0 || c < 0 || channels < 1 || channels > 4)
    throw InputError(where + ": bad matrix header (rows " + std::to_string(r) + ", cols " + std::to_string(c) +
                     ", dt '" + type + "')");
  const int64_t n = r * c * channels;
  const int64_t have = data.empty() || data.isNone() ? 0 : (data.isSeq() ? static_cast<int64_t>(data.size()) : 1);
  if (n != have)
    throw InputError(where + ": matrix is " + std::to_string(r) + "x" + std::to_string(c) + "x" +
                     std::to_string(channels) + " but has " + std::to_string(have) + " numbers");
  if (n == 0) return m;
  try {
    node >> m;
  } catch (const cv::Exception& e) {
    throw InputError(where + ": not a readable matrix (" + e.err + ")");
  }
  return m;
}

}  // namespace digiteyes
