// `citylod perturb INPUT OUT`: a copy of a production with known per-tile colour perturbations.
#include <iostream>
#include <memory>

#include "tools/citylod/commands.h"
#include "tools/perturb/perturb.h"

namespace {

citylod::cli::Register regPerturb(
    "perturb", "copy a production with per-tile gain / gamma / white-balance perturbations from a fixed seed (OBJ tile folder)",
    [](CLI::App& sub) -> citylod::cli::Action {
      struct Args {
        std::string input, output;
        citylod::perturb::PerturbOptions o;
      };
      auto a = std::make_shared<Args>();
      sub.add_option("input", a->input, "production folder, .ply or tileset.json")->required();
      sub.add_option("output", a->output, "folder to write the perturbed OBJ tile folder to")->required();
      sub.add_option("--seed", a->o.seed, "random seed")->capture_default_str();
      sub.add_option("--gain-min", a->o.gainMin)->capture_default_str();
      sub.add_option("--gain-max", a->o.gainMax)->capture_default_str();
      sub.add_option("--gamma-min", a->o.gammaMin)->capture_default_str();
      sub.add_option("--gamma-max", a->o.gammaMax)->capture_default_str();
      sub.add_option("--white-balance", a->o.whiteBalance, "largest relative change of red and blue")->capture_default_str();
      sub.add_option("--jpeg-quality", a->o.jpegQuality)->capture_default_str();
      return [a]() {
        citylod::Diagnostics diag;
        const auto m = citylod::perturb::writePerturbedCopy(a->input, a->output, a->o, diag);
        for (const auto& d : diag.items)
          std::cerr << citylod::severityName(d.severity) << ": " << d.file << ": " << d.message << "\n";
        if (diag.hasErrors()) return 1;
        std::cout << "perturbed " << m["tiles"].size() << " tiles into " << a->output << " (seed " << a->o.seed << ")\n";
        return 0;
      };
    });

}  // namespace
