// digiteyes devices: lists V4L2 capture devices with their formats, sizes and
// frame rates (like `v4l2-ctl --list-formats-ext`) and libcamera cameras (like
// `cam --list`), each with the --source URI that opens it.
#include <linux/videodev2.h>

#include <cstdio>
#include <iostream>
#include <sstream>

#include "app/commands.hpp"
#include "capture/source.hpp"

namespace digiteyes::app {
namespace {

std::string fpsList(const std::vector<double>& fps) {
  std::ostringstream o;
  char buf[32];
  for (double f : fps) {
    std::snprintf(buf, sizeof buf, "%s%.3g", o.tellp() > 0 ? " " : "", f);
    o << buf;
  }
  return o.str();
}

void printV4l2(std::ostream& out) {
  const auto nodes = listV4l2Nodes();
  out << "V4L2 devices:\n";
  if (nodes.empty()) out << "  none (no /dev/video* nodes)\n";
  for (const auto& path : nodes) {
    const V4l2DeviceInfo info = queryV4l2Device(path);
    if (!info.is_capture) {
      out << "  " << path << ": " << info.problem << "\n";
      continue;
    }
    out << "  " << path << ": " << info.driver << " '" << info.card << "' (" << info.bus_info
        << ")  --source v4l2:" << path << "\n";
    for (size_t i = 0; i < info.formats.size(); ++i) {
      const V4l2Format& f = info.formats[i];
      out << "    [" << i << "] '" << f.fourcc << "' (" << f.description << (f.compressed ? ", compressed" : "")
          << ")\n";
      for (const auto& s : f.sizes) {
        out << "        ";
        if (s.min_width == s.max_width && s.min_height == s.max_height)
          out << "Size: Discrete " << s.min_width << "x" << s.min_height;
        else
          out << "Size: Stepwise " << s.min_width << "x" << s.min_height << " - " << s.max_width << "x"
              << s.max_height << " with step " << s.step_width << "/" << s.step_height;
        if (!s.fps.empty()) out << "  fps: " << fpsList(s.fps);
        if (!s.interval_range.empty()) out << "  intervals: " << s.interval_range;
        out << "\n";
      }
    }
  }
}

void printLibcamera(std::ostream& out) {
  std::string problem;
  const auto cams = listLibcameras(&problem);
  out << "libcamera cameras:\n";
  if (!problem.empty()) {
    out << "  unavailable: " << problem << "\n";
    return;
  }
  if (cams.empty()) out << "  none\n";
  for (const auto& c : cams) {
    out << "  " << c.index << ": '" << c.id << "'";
    if (!c.model.empty()) out << " (" << c.model << ")";
    out << "  --source libcamera:" << c.index << "\n";
    for (const auto& f : c.formats) {
      out << "    " << f.pixel_format << ":";
      for (const auto& s : f.sizes) out << " " << s;
      out << "\n";
    }
  }
}

}  // namespace

void addDevicesCommand(CLI::App& app, Run& run) {
  struct Opts {
    bool v4l2_only = false, libcamera_only = false;
  };
  auto o = std::make_shared<Opts>();
  auto* c = app.add_subcommand("devices", "List V4L2 and libcamera cameras with their formats");
  c->add_flag("--v4l2", o->v4l2_only, "Only V4L2 devices");
  c->add_flag("--libcamera", o->libcamera_only, "Only libcamera cameras");
  c->callback([o, &run] {
    run = [o]() {
      const bool both = o->v4l2_only == o->libcamera_only;
      if (both || o->v4l2_only) printV4l2(std::cout);
      if (both || o->libcamera_only) printLibcamera(std::cout);
      return 0;
    };
  });
}

}  // namespace digiteyes::app
