// `citylod seam-picture INPUT OUT.jpg [--a TILE --b TILE]`: a before/after picture of one tile
// border (issue 5): the input on the left, balanced in memory with the default colour options on
// the right (tools/seams borderPicture).
#include <fstream>
#include <iostream>
#include <memory>

#include "tools/citylod/commands.h"
#include "tools/seams/seams.h"

namespace {

citylod::cli::Register regSeamPicture(
    "seam-picture", "before/after JPEG of one tile border: input left, colour-balanced (in memory) right",
    [](CLI::App& sub) -> citylod::cli::Action {
      struct Args {
        std::string input, output;
        citylod::seams::PictureOptions o;
      };
      auto a = std::make_shared<Args>();
      sub.add_option("input", a->input, "production folder, .ply or tileset.json")->required();
      sub.add_option("output", a->output, "JPEG to write")->required();
      sub.add_option("--a", a->o.a, "first tile of the border (default: the largest seam, mean dE x samples)");
      sub.add_option("--b", a->o.b, "second tile of the border");
      sub.add_option("--size", a->o.size, "pixels per panel")->capture_default_str();
      sub.add_option("--radius", a->o.radius, "metres: half the window side (0: two thirds of the border's half length)")
          ->capture_default_str();
      sub.add_option("--quality", a->o.jpegQuality, "JPEG quality")->capture_default_str();
      return [a]() {
        citylod::Diagnostics diag;
        const auto set = citylod::seams::openTiles(a->input, diag);
        if (diag.hasErrors()) {
          std::cerr << diag.summary() << "\n";
          return 1;
        }
        const auto r = citylod::seams::borderPicture(set, a->o);
        for (const auto& d : r.diagnostics.items)
          std::cerr << citylod::severityName(d.severity) << ": " << d.file << ": " << d.message << "\n";
        if (r.jpeg.empty()) return 1;
        std::ofstream f(a->output, std::ios::binary | std::ios::trunc);
        f.write(reinterpret_cast<const char*>(r.jpeg.data()), std::streamsize(r.jpeg.size()));
        if (!f) {
          std::cerr << "cannot write " << a->output << "\n";
          return 1;
        }
        std::printf("%s | %s: seam dE2000 mean %.3f -> %.3f; %zu bytes to %s\n", r.a.c_str(), r.b.c_str(), r.seamBefore,
                    r.seamAfter, r.jpeg.size(), a->output.c_str());
        return 0;
      };
    });

}  // namespace
