// `citylod compare REFERENCE CANDIDATE`: rendered PSNR / SSIM / coverage and bytes per level.
#include <fstream>
#include <iostream>
#include <memory>

#include "tools/citylod/commands.h"
#include "tools/compare/compare.h"

namespace {

struct CompareArgs {
  std::string reference, candidate, json;
  citylod::compare::CompareOptions options;
  bool noNadir = false;
};

citylod::cli::Register regCompare(
    "compare", "rendered fidelity (PSNR, SSIM, coverage) and bytes of a tileset's levels against the finest input",
    [](CLI::App& sub) -> citylod::cli::Action {
      auto a = std::make_shared<CompareArgs>();
      auto& o = a->options;
      sub.add_option("reference", a->reference, "input production (OSGB/OBJ folder, .ply) or a tileset whose leaves are the reference")
          ->required();
      sub.add_option("candidate", a->candidate, "tileset.json (or its folder) to score")->required();
      sub.add_option("--json", a->json, "write the JSON report here");
      sub.add_option("--levels", o.levels, "levels (content depths, 0 = coarsest) to score, e.g. 0,2,3; default all")
          ->delimiter(',');
      sub.add_option("--view-errors", o.viewErrors,
                     "geometric error (m) that sets each scored level's viewing distance, in --levels order; default each level's own")
          ->delimiter(',');
      sub.add_option("--sse", o.sse, "screen-space error (px) each level is viewed at")->capture_default_str();
      sub.add_option("--tileset-sse", o.tilesetSse, "also score the whole tileset refined at this SSE (px), from each level's views");
      sub.add_option("--width", o.width, "render width, px")->capture_default_str();
      sub.add_option("--height", o.height, "render height, px")->capture_default_str();
      sub.add_option("--fov", o.fovYDeg, "vertical field of view, degrees")->capture_default_str();
      sub.add_option("--targets", o.maxTargets, "look-at points per level")->capture_default_str();
      sub.add_option("--azimuths", o.azimuths, "oblique views per target")->capture_default_str();
      sub.add_option("--elevation", o.elevationDeg, "elevation of the oblique views, degrees")->capture_default_str();
      sub.add_flag("--no-nadir", a->noNadir, "no straight-down view");
      sub.add_flag("--bytes-only", o.bytesOnly, "list levels and bytes, render nothing");
      sub.add_option("--dump-images", o.dumpImages, "write every view's reference and candidate render (PNG) here");
      sub.add_option("--supersample", o.supersample,
                     "samples per pixel side, box-filtered (1 = one sample per pixel, the texture's mip level decides)")
          ->capture_default_str()
          ->check(CLI::Range(1, 8));
      return [a]() {
        a->options.nadir = !a->noNadir;
        if (a->options.width < 16 || a->options.height < 16 || a->options.fovYDeg <= 1 || a->options.fovYDeg >= 170 ||
            a->options.sse <= 0) {
          std::cerr << "compare: bad view options (size >= 16 px, 1 < fov < 170, sse > 0)\n";
          return 2;
        }
        const auto rep = citylod::compare::runCompare(a->reference, a->candidate, a->options);
        for (const auto& d : rep.diagnostics.items)
          std::cerr << citylod::severityName(d.severity) << ": " << d.file << ": " << d.message << "\n";
        std::cout << rep.text;
        if (!a->json.empty()) {
          std::ofstream out(a->json);
          out << rep.json.dump(1) << "\n";
          if (!out) {
            std::cerr << "compare: cannot write " << a->json << "\n";
            return 2;
          }
        }
        return rep.exitCode;
      };
    });

}  // namespace
