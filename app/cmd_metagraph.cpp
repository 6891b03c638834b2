// digiteyes metagraph: the occlusion meta-graph of a two-joint mechanism (report
// Sec. 4.3, Fig. 12). Sweeps the joints of two links over their limits, computes
// the occlusion graph of the whole model at every grid point under the motion
// bound, colours the regions where the graph is constant and draws the event
// boundaries between them.
#include <algorithm>
#include <iostream>
#include <map>
#include <numeric>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "app/commands.hpp"
#include "app/common.hpp"
#include "core/error.hpp"
#include "core/output_file.hpp"
#include "core/visibility.hpp"

namespace digiteyes::app {

namespace {

// The joint that turns `link` about an axis in its template plane (the one
// Eq. 5 uses), or its only joint.
int sweptJoint(const HandModel& m, int link, const std::string& name) {
  const Link& l = m.links[link];
  if (l.joints.empty()) throw InputError("--links: link '" + name + "' has no joint to sweep");
  for (int j : l.joints)
    if (std::abs(m.joints[j].axis.z()) < 1e-9) return j;
  return l.joints.front();
}

std::string relationText(const HandModel& m, int a, int b, Relation r) {
  const std::string& na = m.links[a].name;
  const std::string& nb = m.links[b].name;
  switch (r) {
    case Relation::AOccludesB:
      return na + " >> " + nb;
    case Relation::BOccludesA:
      return nb + " >> " + na;
    case Relation::Ambiguous:
      return na + " ? " + nb;
    case Relation::Disjoint:
      break;
  }
  return "";
}

}  // namespace

void addMetagraphCommand(CLI::App& app, Run& run) {
  struct Opts {
    std::string model, links, out, camera;
    double fov = 60, bound_deg = 3;
    int grid = 361, width = 640, height = 480;
  };
  auto o = std::make_shared<Opts>();
  auto* c = app.add_subcommand("metagraph",
                               "Draw the occlusion meta-graph of two joints (report Fig. 12)");
  c->add_option("--model", o->model, "Model YAML (e.g. data/models/two-link.yaml)")->required();
  c->add_option("--links", o->links, "The two links whose joints are swept, 'A,B'")->required();
  c->add_option("--out", o->out, "Output PNG")->required();
  c->add_option("--camera", o->camera, "OpenCV calibration YAML (else --fov)");
  c->add_option("--fov", o->fov, "Horizontal field of view when no --camera, degrees")->check(fovDegrees());
  c->add_option("--bound-deg", o->bound_deg,
                "Per-frame motion bound of each joint, degrees (report: Delta theta)");
  c->add_option("--grid", o->grid, "Grid points per joint");
  c->callback([o, &run] {
    run = [o]() {
      refuseOverwritingInputs("--out", o->out, {o->model, o->camera});
      checkImageOutput(o->out);  // before any work: a known image type, an existing folder
      const HandModel model = loadModel(o->model);
      const Camera cam = cameraFromOptions(o->camera, o->fov, o->width, o->height);
      if (!(o->bound_deg >= 0 && o->bound_deg < 90))
        throw InputError("--bound-deg: expected degrees in [0, 90)");
      if (o->grid < 8 || o->grid > 2000) throw InputError("--grid: expected 8..2000 points");
      const size_t comma = o->links.find(',');
      if (comma == std::string::npos || o->links.find(',', comma + 1) != std::string::npos)
        throw InputError("--links: expected two link names 'A,B', got '" + o->links + "'");
      const std::string name_a = o->links.substr(0, comma), name_b = o->links.substr(comma + 1);
      const int la = model.linkIndex(name_a), lb = model.linkIndex(name_b);
      std::string all;
      for (const auto& l : model.links) all += (all.empty() ? "" : ", ") + l.name;
      if (la < 0)
        throw InputError("--links: no link '" + name_a + "' in " + o->model + " (links: " + all +
                         ")");
      if (lb < 0)
        throw InputError("--links: no link '" + name_b + "' in " + o->model + " (links: " + all +
                         ")");
      if (la == lb) throw InputError("--links: the two links must differ");
      const int j1 = sweptJoint(model, la, name_a), j2 = sweptJoint(model, lb, name_b);
      const Joint& J1 = model.joints[j1];
      const Joint& J2 = model.joints[j2];
      if (!(J1.max_rad > J1.min_rad) || !(J2.max_rad > J2.min_rad))
        throw InputError(o->model + ": the swept joints need a range (min_deg < max_deg)");

      // The meta-graph is over the two joints only: the palm stays where it is.
      VisibilityConfig cfg;
      cfg.joint_bound_rad = o->bound_deg * M_PI / 180;
      cfg.palm_rotation_bound_rad = 0;
      cfg.palm_translation_bound_mm = 0;
      cfg.cull_outside_image = false;
      VisibilityAnalyzer analyzer(model, cfg);
      const int n = static_cast<int>(model.links.size());
      const int N = o->grid;
      cv::Mat labels(N, N, CV_32S);  // row 0 = largest theta2
      std::map<std::vector<uint8_t>, int> ids;
      std::vector<std::vector<uint8_t>> sigs;
      std::vector<int> counts;
      HandState s = HandState::rest(model);
      for (int r = 0; r < N; ++r) {
        const double t2 = J2.max_rad - (J2.max_rad - J2.min_rad) * r / (N - 1);
        for (int col = 0; col < N; ++col) {
          const double t1 = J1.min_rad + (J1.max_rad - J1.min_rad) * col / (N - 1);
          s.joints_rad[j1] = t1;
          s.joints_rad[j2] = t2;
          const VisibilityOrder v = analyzer.compute(cam, s, Eigen::VectorXd());
          std::vector<uint8_t> sig;
          for (int a = 0; a < n; ++a)
            for (int b = a + 1; b < n; ++b) sig.push_back(static_cast<uint8_t>(v.relationOf(a, b)));
          auto [it, added] = ids.emplace(sig, static_cast<int>(sigs.size()));
          if (added) sigs.push_back(sig), counts.push_back(0);
          ++counts[it->second];
          labels.at<int>(r, col) = it->second;
        }
      }
      // Regions by size, largest first, for stable numbers and legend order.
      std::vector<int> rank(sigs.size());
      std::iota(rank.begin(), rank.end(), 0);
      std::stable_sort(rank.begin(), rank.end(),
                       [&](int x, int y) { return counts[x] > counts[y]; });
      std::vector<int> number(sigs.size());
      for (size_t i = 0; i < rank.size(); ++i) number[rank[i]] = static_cast<int>(i) + 1;
      // As in Fig. 12 the hue says how the two swept links relate (grey: disjoint,
      // orange: A >> B, blue: B >> A, hatched: ambiguous); shades tell apart the
      // regions where the rest of the graph differs.
      const int pair_index = [&] {
        int k = 0;
        for (int a = 0; a < n; ++a)
          for (int b = a + 1; b < n; ++b, ++k)
            if ((a == la && b == lb) || (a == lb && b == la)) return k;
        return 0;
      }();
      auto pairRel = [&](int id) {
        Relation r = static_cast<Relation>(sigs[id][pair_index]);
        return la < lb ? r : swapRelation(r);  // as (A, B)
      };
      std::map<int, int> shade_count;
      std::vector<int> shade(sigs.size());
      for (int id : rank) shade[id] = shade_count[static_cast<int>(pairRel(id))]++;
      auto colourOf = [&](int id) {
        static const double hue[4] = {0, 22, 105, 0};  // OpenCV hue (0..180): -, orange, blue, red
        const Relation r = pairRel(id);
        const int k = shade[id];
        const double v = 235 - 28 * (k % 5),
                     sat = r == Relation::Disjoint ? 0 : 150 - 18 * (k / 5 % 3);
        cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar(hue[static_cast<int>(r)], sat, v)), bgr;
        cv::cvtColor(hsv, bgr, cv::COLOR_HSV2BGR);
        const cv::Vec3b c3 = bgr.at<cv::Vec3b>(0, 0);
        return cv::Scalar(c3[0], c3[1], c3[2]);
      };
      auto ambiguous = [&](int id) {
        return std::any_of(sigs[id].begin(), sigs[id].end(), [](uint8_t b) {
          return b == static_cast<uint8_t>(Relation::Ambiguous);
        });
      };

      const int P = 540, left = 80, top = 50, bottom = 70, legend_w = 470;
      const int legend_h = 60 + 16 * static_cast<int>(sigs.size()) + 110;
      cv::Mat img(std::max(top + P + bottom, legend_h), left + P + 20 + legend_w, CV_8UC3,
                  cv::Scalar(255, 255, 255));
      cv::Mat up;
      cv::resize(labels, up, cv::Size(P, P), 0, 0, cv::INTER_NEAREST);
      auto pixelColour = [&](int id, int x, int y) {
        cv::Scalar col = colourOf(id);
        if (ambiguous(id) && ((x + y) / 6) % 2 == 0)
          col *= 0.65;  // hatched: an occlusion ambiguity
        return cv::Vec3b(cv::saturate_cast<uchar>(col[0]), cv::saturate_cast<uchar>(col[1]),
                         cv::saturate_cast<uchar>(col[2]));
      };
      for (int y = 0; y < P; ++y)
        for (int x = 0; x < P; ++x) {
          const int id = up.at<int>(y, x);
          const bool edge = (x + 1 < P && up.at<int>(y, x + 1) != id) ||
                            (y + 1 < P && up.at<int>(y + 1, x) != id);
          img.at<cv::Vec3b>(top + y, left + x) = edge ? cv::Vec3b(0, 0, 0) : pixelColour(id, x, y);
        }
      cv::rectangle(img, cv::Rect(left - 1, top - 1, P + 2, P + 2), cv::Scalar(0, 0, 0), 1);
      const auto font = cv::FONT_HERSHEY_SIMPLEX;
      auto text = [&](const std::string& t, cv::Point at, double scale = 0.45, int thick = 1) {
        cv::putText(img, t, at, font, scale, cv::Scalar(0, 0, 0), thick, cv::LINE_AA);
      };
      // Region numbers at the middle of each region's largest piece.
      for (int id : rank) {
        cv::Mat mask = up == id, lab, stats, cents;
        const int m = cv::connectedComponentsWithStats(mask, lab, stats, cents, 4);
        int best = 0;
        for (int q = 1; q < m; ++q)
          if (best == 0 ||
              stats.at<int>(q, cv::CC_STAT_AREA) > stats.at<int>(best, cv::CC_STAT_AREA))
            best = q;
        if (best == 0 || stats.at<int>(best, cv::CC_STAT_AREA) < 250) continue;
        // A point of the piece nearest its centroid (pieces need not be convex).
        const cv::Point2d cen(cents.at<double>(best, 0), cents.at<double>(best, 1));
        cv::Point at(-1, -1);
        double bd = 1e18;
        for (int y = 0; y < P; y += 2)
          for (int x = 0; x < P; x += 2)
            if (lab.at<int>(y, x) == best) {
              const double d = std::hypot(x - cen.x, y - cen.y);
              if (d < bd) bd = d, at = {x, y};
            }
        const std::string t = std::to_string(number[id]);
        text(t, {left + at.x - 4 * static_cast<int>(t.size()), top + at.y + 5}, 0.45, 1);
      }
      // Ticks every 45 degrees inside each range.
      auto ticks = [&](const Joint& J, bool horizontal) {
        const double lo = J.min_rad * 180 / M_PI, hi = J.max_rad * 180 / M_PI;
        for (int d = static_cast<int>(std::ceil(lo / 45)) * 45; d <= hi + 1e-9; d += 45) {
          const double f = (d - lo) / (hi - lo);
          const std::string t = std::to_string(d);
          if (horizontal) {
            const int x = left + static_cast<int>(std::lround(f * (P - 1)));
            cv::line(img, {x, top + P}, {x, top + P + 6}, cv::Scalar(0, 0, 0));
            text(t, {x - 4 * static_cast<int>(t.size()), top + P + 22});
          } else {
            const int y = top + P - 1 - static_cast<int>(std::lround(f * (P - 1)));
            cv::line(img, {left - 6, y}, {left, y}, cv::Scalar(0, 0, 0));
            text(t, {left - 12 - 8 * static_cast<int>(t.size()), y + 5});
          }
        }
      };
      ticks(J1, true);
      ticks(J2, false);
      text("theta1 = " + J1.name + " of " + name_a + " (deg)", {left + P / 2 - 140, top + P + 50},
           0.5);
      cv::Mat label_img(24, 320, CV_8UC3, cv::Scalar(255, 255, 255));
      cv::putText(label_img, "theta2 = " + J2.name + " of " + name_b + " (deg)", {4, 17}, font, 0.5,
                  cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
      cv::Mat rotated;
      cv::rotate(label_img, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
      rotated.copyTo(img(cv::Rect(8, top + P / 2 - 160, rotated.cols, rotated.rows)));
      std::ostringstream title;
      title << "Occlusion meta-graph of '" << model.name << "': motion bound +-" << o->bound_deg
            << " deg/frame; black lines: occlusion events";
      text(title.str(), {left, 30}, 0.55);
      // Legend: the colour key of the swept pair, then every region's graph.
      const int lx = left + P + 20;
      int y = top + 6;
      auto swatch = [&](int id_or_minus, cv::Scalar col, bool hatch, int at_y) {
        for (int py = at_y - 11; py < at_y + 3; ++py)
          for (int px = lx; px < lx + 20; ++px) {
            cv::Scalar sc = id_or_minus >= 0 ? colourOf(id_or_minus) : col;
            if (hatch && ((px + py) / 6) % 2 == 0) sc *= 0.65;
            img.at<cv::Vec3b>(py, px) =
                cv::Vec3b(cv::saturate_cast<uchar>(sc[0]), cv::saturate_cast<uchar>(sc[1]),
                          cv::saturate_cast<uchar>(sc[2]));
          }
        cv::rectangle(img, cv::Rect(lx, at_y - 11, 20, 14), cv::Scalar(0, 0, 0), 1);
      };
      text("hue: " + name_a + " vs " + name_b + " (Eq. 5)", {lx, y}, 0.5);
      y += 20;
      const std::pair<Relation, std::string> key[] = {
          {Relation::Disjoint, "disjoint"},
          {Relation::AOccludesB, name_a + " >> " + name_b},
          {Relation::BOccludesA, name_b + " >> " + name_a}};
      for (const auto& [rel, label] : key) {
        int id = -1;
        for (int q : rank)
          if (pairRel(q) == rel) {
            id = q;
            break;
          }
        if (id < 0) continue;
        swatch(id, {}, false, y);
        text(label, {lx + 28, y});
        y += 18;
      }
      swatch(-1, {200, 200, 200}, true, y);
      text("hatched: an occlusion ambiguity in the graph", {lx + 28, y});
      y += 26;
      // Only the relations that differ between regions are listed per region.
      const size_t npairs = sigs.front().size();
      std::vector<bool> varies(npairs, false);
      for (size_t k = 0; k < npairs; ++k)
        for (const auto& sg : sigs) varies[k] = varies[k] || sg[k] != sigs.front()[k];
      const size_t kMaxChars = static_cast<size_t>(legend_w / 6.2) - 6;
      auto clip = [&](std::string t) {
        return t.size() > kMaxChars ? t.substr(0, kMaxChars - 3) + "..." : t;
      };
      int same = 0;
      for (size_t k = 0; k < npairs; ++k)
        same += !varies[k] && sigs.front()[k] != static_cast<uint8_t>(Relation::Disjoint);
      if (same > 0) {
        text(clip(std::to_string(same) +
                  " non-disjoint relations hold in every region (not listed)"),
             {lx, y}, 0.4);
        y += 16;
      }
      text("regions of constant occlusion graph (% of the square):", {lx, y}, 0.45);
      y += 18;
      for (int id : rank) {
        swatch(id, {}, ambiguous(id), y);
        std::ostringstream line;
        line.precision(1);
        line << std::fixed << number[id] << ": " << 100.0 * counts[id] / (double(N) * N) << "%  ";
        int k = 0;
        bool any = false;
        for (int a = 0; a < n; ++a)
          for (int b = a + 1; b < n; ++b, ++k) {
            if (!varies[k]) continue;
            const std::string t = relationText(model, a, b, static_cast<Relation>(sigs[id][k]));
            if (!t.empty()) line << (any ? ", " : "") << t, any = true;
          }
        if (!any) line << (same ? "no other relation" : "all disjoint");
        text(clip(line.str()), {lx + 28, y}, 0.4);
        y += 16;
      }
      writeImageFile(o->out, img);
      std::cout << "wrote " << o->out << ": " << sigs.size()
                << " regions of constant occlusion graph over " << J1.name << " x " << J2.name
                << "\n";
      return 0;
    };
  });
}

}  // namespace digiteyes::app
