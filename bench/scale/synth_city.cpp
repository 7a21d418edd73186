// bench_scale_synth OUT --tiles N [...]: a synthetic city for bench/scale/run.sh (the same
// files as `citylod synth` with the same options; --threads only changes the speed).
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdio>
#include <iostream>

#include "tools/synth/synth.h"

int main(int argc, char** argv) {
  CLI::App app{"synthetic city for the scale benchmark"};
  citylod::SynthOptions o;
  std::string out;
  int tiles = 0;
  app.add_option("output", out, "output folder")->required();
  app.add_option("--tiles", tiles, "tiles per side (sets --tiles-x and --tiles-y)");
  app.add_option("--tiles-x", o.tilesX, "tiles east-west")->capture_default_str();
  app.add_option("--tiles-y", o.tilesY, "tiles north-south")->capture_default_str();
  app.add_option("--ground-cells", o.groundCells, "ground grid cells per tile side")->capture_default_str();
  app.add_option("--texture-size", o.textureSize, "atlas side, pixels")->capture_default_str();
  app.add_option("--buildings", o.buildingsPerTile, "buildings per tile")->capture_default_str();
  app.add_option("--seed", o.seed, "random seed")->capture_default_str();
  app.add_option("--colour-drift", o.colourDrift, "per-tile colour drift 0..1")->capture_default_str();
  app.add_option("--threads", o.threads, "tiles generated at once, 0 = all cores")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  if (tiles > 0) o.tilesX = o.tilesY = tiles;
  const auto t0 = std::chrono::steady_clock::now();
  citylod::SynthStats stats;
  const auto d = citylod::synthesizeCity(out, o, &stats);
  std::cerr << d.summary();
  if (d.hasErrors()) return 1;
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("%s: %zu tiles, %llu triangles, %.1f s (%.2f s per tile)\n", out.c_str(), stats.tiles.size(),
              (unsigned long long)stats.triangles, s, s / double(stats.tiles.size()));
  return 0;
}
