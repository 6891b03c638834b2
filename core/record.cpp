#include "core/record.hpp"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <exception>
#include <fstream>

#include <stdio_ext.h>
#include <sys/stat.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "core/error.hpp"

namespace digiteyes {

using nlohmann::json;

namespace {
json num(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }
}  // namespace

double FrameRecord::stateValue(const std::string& name, double fallback) const {
  for (const auto& [n, v] : state)
    if (n == name) return v;
  return fallback;
}
const Eigen::Vector2d* FrameRecord::keypoint2d(const std::string& name) const {
  for (const auto& [n, v] : keypoints2d)
    if (n == name) return &v;
  return nullptr;
}
const Eigen::Vector3d* FrameRecord::keypoint3d(const std::string& name) const {
  for (const auto& [n, v] : keypoints3d)
    if (n == name) return &v;
  return nullptr;
}

std::string toJsonLine(const FrameRecord& r) {
  json j = json::object();
  j["frame"] = r.frame;
  j["t"] = num(r.t);
  json s = json::object();
  for (const auto& [n, v] : r.state) s[n] = num(v);
  j["state"] = s;
  json k2 = json::object();
  for (const auto& [n, v] : r.keypoints2d) k2[n] = {num(v.x()), num(v.y())};
  j["keypoints2d"] = k2;
  json k3 = json::object();
  for (const auto& [n, v] : r.keypoints3d) k3[n] = {num(v.x()), num(v.y()), num(v.z())};
  j["keypoints3d"] = k3;
  j["residual"] = num(r.residual);
  j["visibility_order"] = r.visibility_order;
  j["iterations"] = r.iterations;
  j["ms"] = num(r.ms);
  j["lost"] = r.lost;
  json links = json::object();
  for (const auto& [n, v] : r.links) {
    links[n] = {{"visible", num(v.visible)}, {"occluded_by", v.occluded_by}};
    if (v.match && std::isfinite(*v.match)) links[n]["match"] = num(*v.match);
    if (v.detector_agrees) links[n]["detector_agrees"] = *v.detector_agrees;
  }
  j["links"] = links;
  json kv = json::object();
  for (const auto& [n, v] : r.keypoints_visible) kv[n] = v;
  j["keypoints_visible"] = kv;
  if (r.skipped) j["skipped"] = true;
  if (!r.phase.empty()) j["phase"] = r.phase;
  for (const auto& [n, v] : r.extra) j[n] = num(v);
  if (!r.events.empty()) j["events"] = r.events;
  return j.dump();
}

namespace {

double getNum(const json& v, const std::string& where) {
  if (!v.is_number()) throw InputError(where + ": expected a number");
  return v.get<double>();
}

}  // namespace

FrameRecord parseJsonLine(const std::string& line, const std::string& origin) {
  json j;
  try {
    j = json::parse(line);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for 1e400 (found by tests/fuzz)
    throw InputError(origin + ": not valid JSON (" + std::string(e.what()) + ")");
  }
  if (!j.is_object()) throw InputError(origin + ": expected a JSON object");
  FrameRecord r;
  const std::string o = origin + ": ";
  if (!j.contains("frame")) throw InputError(o + "frame: missing");
  // Range-checked before the conversions: out of range they are undefined.
  const double frame = getNum(j["frame"], o + "frame");
  if (!(std::abs(frame) < 1e15) || frame != std::floor(frame)) throw InputError(o + "frame: expected a whole number");
  r.frame = static_cast<int64_t>(frame);
  if (j.contains("t")) r.t = getNum(j["t"], o + "t");
  if (j.contains("state")) {
    if (!j["state"].is_object()) throw InputError(o + "state: expected an object");
    for (auto& [n, v] : j["state"].items()) r.state.emplace_back(n, getNum(v, o + "state." + n));
  }
  auto vecN = [&](const json& v, const std::string& where, int n) {
    if (!v.is_array() || static_cast<int>(v.size()) != n)
      throw InputError(where + ": expected [" + std::string(n == 2 ? "x, y" : "x, y, z") + "]");
    Eigen::Vector3d out(0, 0, 0);
    for (int i = 0; i < n; ++i) out[i] = getNum(v[i], where);
    return out;
  };
  if (j.contains("keypoints2d")) {
    if (!j["keypoints2d"].is_object()) throw InputError(o + "keypoints2d: expected an object");
    for (auto& [n, v] : j["keypoints2d"].items())
      r.keypoints2d.emplace_back(n, vecN(v, o + "keypoints2d." + n, 2).head<2>());
  }
  if (j.contains("keypoints3d")) {
    if (!j["keypoints3d"].is_object()) throw InputError(o + "keypoints3d: expected an object");
    for (auto& [n, v] : j["keypoints3d"].items())
      r.keypoints3d.emplace_back(n, vecN(v, o + "keypoints3d." + n, 3));
  }
  if (j.contains("residual") && !j["residual"].is_null()) r.residual = getNum(j["residual"], o + "residual");
  if (j.contains("visibility_order") && j["visibility_order"].is_array())
    for (auto& v : j["visibility_order"])
      if (v.is_string()) r.visibility_order.push_back(v.get<std::string>());
  if (j.contains("iterations") && j["iterations"].is_number()) {
    const double it = j["iterations"].get<double>();
    if (!(it >= 0 && it <= 1e9)) throw InputError(o + "iterations: expected a count");
    r.iterations = static_cast<int>(it);
  }
  if (j.contains("ms") && j["ms"].is_number()) r.ms = j["ms"].get<double>();
  if (j.contains("lost")) {
    if (!j["lost"].is_boolean()) throw InputError(o + "lost: expected true or false");
    r.lost = j["lost"].get<bool>();
  }
  if (j.contains("links") && j["links"].is_object()) {
    for (auto& [n, v] : j["links"].items()) {
      LinkVisibility lv;
      if (!v.is_object() || !v.contains("visible"))
        throw InputError(o + "links." + n + ": expected {\"visible\": ..., \"occluded_by\": [...]}");
      lv.visible = getNum(v["visible"], o + "links." + n + ".visible");
      if (v.contains("occluded_by") && v["occluded_by"].is_array())
        for (auto& x : v["occluded_by"])
          if (x.is_string()) lv.occluded_by.push_back(x.get<std::string>());
      if (v.contains("match")) lv.match = getNum(v["match"], o + "links." + n + ".match");
      if (v.contains("detector_agrees")) {
        if (!v["detector_agrees"].is_boolean())
          throw InputError(o + "links." + n + ".detector_agrees: expected true or false");
        lv.detector_agrees = v["detector_agrees"].get<bool>();
      }
      r.links.emplace_back(n, lv);
    }
  }
  if (j.contains("keypoints_visible") && j["keypoints_visible"].is_object())
    for (auto& [n, v] : j["keypoints_visible"].items()) {
      if (!v.is_boolean()) throw InputError(o + "keypoints_visible." + n + ": expected true or false");
      r.keypoints_visible.emplace_back(n, v.get<bool>());
    }
  if (j.contains("skipped") && j["skipped"].is_boolean()) r.skipped = j["skipped"].get<bool>();
  if (j.contains("phase") && j["phase"].is_string()) r.phase = j["phase"].get<std::string>();
  return r;
}

std::vector<NumberedRecord> readNumberedJsonLines(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open file");
  std::vector<NumberedRecord> out;
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string origin = path + ":" + std::to_string(n);
    if (in.eof())  // the last line had no newline: a writer was cut off mid-line
      throw InputError(origin + ": truncated last line (no newline)");
    out.push_back({n, parseJsonLine(line, origin)});
  }
  return out;
}

std::vector<FrameRecord> readJsonLines(const std::string& path) {
  std::vector<FrameRecord> out;
  for (auto& r : readNumberedJsonLines(path)) out.push_back(std::move(r.record));
  return out;
}

JsonLinesWriter::JsonLinesWriter(const std::string& path) : path_(path) {
  struct stat st;
  created_ = ::stat(path.c_str(), &st) != 0 && errno == ENOENT;
  f_ = std::fopen(path.c_str(), "wb");
  if (!f_) throw InputError(path + ": cannot open for writing: " + std::strerror(errno));
}

JsonLinesWriter::~JsonLinesWriter() {
  if (f_) {
    std::fclose(f_);
    if (created_ && !wrote_) ::unlink(path_.c_str());
  }
}

void JsonLinesWriter::writeRaw(const std::string& s) {
  if (!f_) throw InputError(path_ + ": writer is closed");
  std::string line = s + "\n";
  // One fwrite + fflush per line; on a failure (disk full) the file is cut
  // back to the end of the last complete line, so every line in it parses,
  // and the failure is reported, never silently continued.
  const long before = std::ftell(f_);
  if (std::fwrite(line.data(), 1, line.size(), f_) != line.size() || std::fflush(f_) != 0) {
    const int err = errno;
    // Drop what stdio still buffers (fclose would write it after the cut),
    // then cut; best effort: pipes and character devices cannot be cut.
    std::FILE* f = f_;
    f_ = nullptr;
    __fpurge(f);
    if (before >= 0 && ::ftruncate(::fileno(f), before) != 0) {
      // Nothing more to do: the reader reports the incomplete last line.
    }
    std::fclose(f);
    if (created_ && !wrote_) ::unlink(path_.c_str());  // nothing of this run in it
    throw InputError(path_ + ": write failed: " + std::strerror(err));
  }
  wrote_ = true;
}

void JsonLinesWriter::close() {
  if (f_ && std::fclose(f_) != 0) {
    f_ = nullptr;
    throw InputError(path_ + ": close failed: " + std::strerror(errno));
  }
  if (f_ && created_ && !wrote_) ::unlink(path_.c_str());  // a run that wrote nothing leaves nothing
  f_ = nullptr;
}

LineTee::LineTee(std::vector<std::unique_ptr<LineSink>> sinks) : sinks_(std::move(sinks)) {
  for (const auto& k : sinks_) name_ += (name_.empty() ? "" : ", ") + k->name();
}

void LineTee::writeRaw(const std::string& json_line) {
  for (auto& k : sinks_) k->writeRaw(json_line);
}

void LineTee::close() {
  std::exception_ptr first;
  for (auto& k : sinks_) {
    try {
      k->close();
    } catch (...) {
      if (!first) first = std::current_exception();
    }
  }
  if (first) std::rethrow_exception(first);
}

std::string LineTee::report() const {
  std::string r;
  for (const auto& k : sinks_) {
    const std::string one = k->report();
    if (!one.empty()) r += (r.empty() ? "" : "; ") + one;
  }
  return r;
}

std::unique_ptr<LineSink> openLineSinks(const std::vector<std::string>& specs,
                                        const std::function<std::unique_ptr<LineSink>(const std::string&)>& open_one) {
  std::vector<std::unique_ptr<LineSink>> sinks;
  for (size_t i = 0; i < specs.size(); ++i) {
    for (size_t j = 0; j < i; ++j)
      if (specs[j] == specs[i]) throw InputError("--out " + specs[i] + ": given twice");
    if (open_one)
      sinks.push_back(open_one(specs[i]));
    else
      sinks.push_back(std::make_unique<JsonLinesWriter>(specs[i]));
  }
  if (sinks.empty()) return nullptr;
  if (sinks.size() == 1) return std::move(sinks[0]);
  return std::make_unique<LineTee>(std::move(sinks));
}

}  // namespace digiteyes
