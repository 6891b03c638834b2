// digiteyes synth: renders a ground-truth sequence of a named scenario into a
// folder: numbered PNG frames, camera.yaml, model.yaml, sequence.json and
// truth.jsonl (with --maps also label and depth maps). truth.jsonl is written as truth.jsonl.part
// and renamed only when every frame is written, so a killed run never leaves a truth file that
// looks complete.
#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "app/commands.hpp"
#include "app/common.hpp"
#include "core/error.hpp"
#include "core/std_regex.hpp"
#include "core/output_file.hpp"
#include "core/record.hpp"
#include "core/synth/scenarios.hpp"

namespace digiteyes::app {

namespace fs = std::filesystem;

namespace {

std::string scenarioList() {
  std::string out;
  for (const auto& s : scenarios())
    out += "  " + s.name + " (" + std::to_string(s.frames) + " frames): " + s.description + "\n";
  return out;
}

}  // namespace

void addSynthCommand(CLI::App& app, Run& run) {
  struct Opts {
    std::string scenario, out, size = "640x480";
    uint64_t seed = 1;
    int frames = 0;
    bool list = false, maps = false, force = false;
    std::string skin = "textured";
    uint64_t person = 0;
  };
  auto o = std::make_shared<Opts>();
  auto* c = app.add_subcommand(
      "synth", "Render a ground-truth sequence of a scenario (frames, camera, truth.jsonl)");
  c->add_option("--scenario", o->scenario, "Scenario name (--list shows them)");
  c->add_option("--out", o->out, "Output folder (created)");
  c->add_option("--size", o->size, "Image size WIDTHxHEIGHT")->default_str("640x480");
  c->add_option("--seed", o->seed, "Seed of the background texture and sensor noise")
      ->check(numberIn(0, 1e15, "a whole number 0..1000000000000000", true))
      ->default_str("1");
  c->add_option("--frames", o->frames, "Render only the first N frames (default: all)")
      ->check(numberIn(1, 1e6, "a number of frames, 1 or more", true));
  c->add_flag("--maps", o->maps,
              "Also write labels/NNNNNN.png (16-bit: 0 none, k+1 link k) and depth/NNNNNN.png "
              "(16-bit, 0.1 mm)");
  c->add_option("--skin", o->skin,
                 "textured: the renderer's skin (mottling, creases, nails); plain: a smooth hand, shading only")
      ->default_str("textured");
  c->add_option("--person", o->person,
                "0: the model's own hand; N: another person's hand drawn from N (bones, widths, palm; "
                "model.yaml stays the shipped model, the truth is that hand's)")
      ->check(numberIn(0, 1e9, "a whole number 0..1000000000", true))
      ->default_str("0");
  c->add_flag("--list", o->list, "List the scenarios and what each tests");
  c->add_flag("--force", o->force,
              "Render into a folder that synth did not write (its NNNNNN.png frames are replaced)");
  c->callback([o, &run] {
    run = [o]() {
      if (o->list) {
        std::cout << scenarioList();
        return 0;
      }
      if (o->scenario.empty())
        throw InputError("--scenario: missing (valid: " + [] {
          std::string v;
          for (const auto& s : scenarios()) v += (v.empty() ? "" : ", ") + s.name;
          return v;
        }() + ")");
      if (o->out.empty()) throw InputError("--out: missing (the output folder)");
      const cv::Size size = parseImageSize(o->size);
      scenarioInfo(o->scenario);  // unknown names fail here, before any file is touched
      if (o->skin != "textured" && o->skin != "plain")
        throw InputError("--skin: expected textured or plain, got '" + o->skin + "'");
      SynthLook look;
      look.plain_skin = o->skin == "plain";
      look.person = o->person;
      SyntheticSequence seq(o->scenario, size, o->seed, dataPath(""), look);
      const int total = seq.numFrames();
      if (o->frames < 0 || o->frames > total)
        throw InputError("--frames: expected 1.." + std::to_string(total) + " for scenario " +
                         o->scenario + ", got " + std::to_string(o->frames));
      const int n = o->frames > 0 ? o->frames : total;

      const fs::path dir(o->out);
      std::error_code ec;
      // Re-rendering replaces the NNNNNN.png frames of the folder: only a
      // folder synth wrote (its sequence.json or truth.jsonl, or the
      // truth.jsonl.part of a run cut short), an empty one, or --force.
      if (fs::is_directory(dir, ec) && !o->force && !fs::exists(dir / "sequence.json", ec) &&
          !fs::exists(dir / "truth.jsonl", ec) && !fs::exists(dir / "truth.jsonl.part", ec) &&
          fs::directory_iterator(dir, ec) != fs::directory_iterator())
        throw InputError("--out " + o->out +
                         ": the folder has files and is not one `digiteyes synth` wrote (no sequence.json); "
                         "its NNNNNN.png frames would be replaced: choose a new folder, or pass --force");
      if (fs::exists(dir, ec) && !fs::is_directory(dir, ec))
        throw InputError("--out " + o->out + ": is a file, expected a folder");
      fs::create_directories(dir, ec);
      if (!fs::is_directory(dir))
        throw InputError(o->out + ": cannot create the output folder" +
                         (ec ? ": " + ec.message() : ""));
      // A truth file (or frames) left by an earlier run must not stand beside
      // this run's frames.
      const fs::path truth = dir / "truth.jsonl", part = dir / "truth.jsonl.part";
      static const std::regex frame_re(R"(^[0-9]{6}\.png$)");
      for (const auto& p : {truth, part, dir / "sequence.json"}) fs::remove(p, ec);
      for (const auto& e : fs::directory_iterator(dir))
        if (e.is_regular_file() && std::regex_match(e.path().filename().string(), frame_re))
          fs::remove(e.path(), ec);

      if (o->maps)
        for (const char* sub : {"labels", "depth"}) {
          fs::create_directories(dir / sub, ec);
          for (const auto& e : fs::directory_iterator(dir / sub))
            if (e.is_regular_file() && std::regex_match(e.path().filename().string(), frame_re))
              fs::remove(e.path(), ec);
        }
      saveCamera(seq.camera(), (dir / "camera.yaml").string());
      fs::copy_file(seq.modelPath(), dir / "model.yaml", fs::copy_options::overwrite_existing, ec);
      if (ec)
        throw InputError((dir / "model.yaml").string() +
                         ": cannot copy the model: " + ec.message());

      const auto t0 = std::chrono::steady_clock::now();
      const std::clock_t c0 = std::clock();
      double render_ms = 0;
      {
        JsonLinesWriter w(part.string());
        const std::vector<int> png = {cv::IMWRITE_PNG_COMPRESSION, 1};
        for (int i = 0; i < n; ++i) {
          const auto r0 = std::chrono::steady_clock::now();
          const RenderedFrame f = seq.render(i);
          render_ms +=
              std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - r0)
                  .count();
          char name[32];
          std::snprintf(name, sizeof name, "%06d.png", i);
          const fs::path img = dir / name;
          if (!cv::imwrite(img.string(), f.image, png))
            throw InputError(img.string() + ": cannot write image");
          if (o->maps) {
            cv::Mat lab16, dep16;
            f.labels.convertTo(lab16, CV_16U, 1, 1);  // -1 (none) -> 0
            f.depth.convertTo(dep16, CV_16U, 10.0);   // mm -> 0.1 mm, 0 where no link
            for (const auto& [sub, m] :
                 {std::pair<const char*, const cv::Mat&>{"labels", lab16}, {"depth", dep16}}) {
              const fs::path p = dir / sub / name;
              if (!cv::imwrite(p.string(), m, png))
                throw InputError(p.string() + ": cannot write image");
            }
          }
          w.write(f.truth);
        }
        w.close();
      }
      const double secs =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const double cpu_secs = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
      nlohmann::json meta = {{"scenario", o->scenario},  {"description", seq.info().description},
                             {"seed", o->seed},          {"width", size.width},
                             {"height", size.height},    {"frames", n},
                             {"scenario_frames", total}, {"fps", seq.fps()},
                             {"model", "model.yaml"},    {"model_source", seq.info().model_file},
                             {"camera", "camera.yaml"},  {"truth", "truth.jsonl"},
                             {"skin", o->skin},          {"person", o->person}};
      writeOutputFile((dir / "sequence.json").string(), meta.dump(2) + "\n");
      fs::rename(part, truth, ec);
      if (ec) throw InputError(truth.string() + ": cannot rename from .part: " + ec.message());
      std::cout << "wrote " << n << " frames of " << o->scenario << " (" << size.width << "x"
                << size.height << ", seed " << o->seed << ") to " << o->out << " in " << secs
                << " s: render " << render_ms / n << " ms/frame wall, all work "
                << 1000 * cpu_secs / n << " ms/frame CPU\n";
      return 0;
    };
  });
}

}  // namespace digiteyes::app
