// digiteyes eval: compares a tracking output with ground truth (core/eval/eval.hpp);
// prints a table, optionally writes the numbers as JSON and the plots as PNG.
#include <filesystem>
#include <fstream>
#include <iostream>

#include "app/commands.hpp"
#include "app/common.hpp"
#include "core/error.hpp"
#include "core/output_file.hpp"
#include "core/eval/eval.hpp"

namespace digiteyes::app {

void addEvalCommand(CLI::App& app, Run& run) {
  struct Opts {
    std::string truth, track, plots, json, note;
  };
  auto o = std::make_shared<Opts>();
  auto* c = app.add_subcommand(
      "eval", "Evaluate a tracking output against ground truth (table, JSON, plots)");
  c->add_option("--truth", o->truth, "Ground truth JSON lines (truth.jsonl of `digiteyes synth`)")
      ->required();
  c->add_option("--track", o->track, "Tracking output JSON lines (`digiteyes track --out`)")
      ->required();
  c->add_option("--plots", o->plots, "Folder for the PNG plots (created)");
  c->add_option("--json", o->json, "Write the numbers to this JSON file");
  c->add_option("--note", o->note, "A note added to the plot titles (e.g. what the track is)");
  c->callback([o, &run] {
    run = [o]() {
      refuseOverwritingInputs("--json", o->json, {o->truth, o->track});
      refuseOverwritingInputs("--plots", o->plots, {o->truth, o->track});
      if (!o->json.empty()) OutputFile check(o->json);  // its folder exists: before the work and the table
      const EvalResult r = evaluateFiles(o->truth, o->track);
      std::cout << formatEvalTable(r);
      if (!o->json.empty()) {
        writeOutputFile(o->json, evalToJson(r));
        std::cout << "\nwrote " << o->json << "\n";
      }
      if (!o->plots.empty())
        for (const auto& p : writeEvalPlots(r, o->plots, o->note))
          std::cout << "wrote " << p << "\n";
      return 0;
    };
  });
}

}  // namespace digiteyes::app
