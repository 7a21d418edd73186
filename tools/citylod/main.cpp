// citylod: the command line. Thin subcommands over engine/, stages/ and tools/.
#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>

#include "engine/config.h"
#include "tools/citylod/commands.h"
#include "tools/convert/convert.h"
#include "tools/inspect/inspect.h"
#include "engine/pipeline.h"
#include "storage/tile_store.h"
#include "tools/check/check.h"
#include "tools/cracks/cracks.h"
#include "tools/seams/seams.h"
#include "tools/serve/serve.h"
#include "tools/synth/synth.h"

namespace fs = std::filesystem;
using namespace citylod;

namespace {

std::shared_ptr<spdlog::logger> makeLogger(bool verbose) { return citylod::cli::logger(verbose); }

/// --srs, --origin, --height-offset, --vertical (build, convert): replace georef.* of the config.
struct GeorefFlags {
  std::string srs, origin, vertical;
  std::optional<double> heightOffset;
  void add(CLI::App* sub) {
    sub->add_option("--srs", srs, "the input's SRS: EPSG:n, or a file holding a WKT (overrides georef.srs; "
                                  "needed, or --origin, where there is no metadata.xml)");
    sub->add_option("--origin", origin, "LAT,LON,H: WGS84 degrees and height of the input's (0,0,0), the frame "
                                        "being ENU there (overrides georef.origin)");
    sub->add_option("--height-offset", heightOffset, "metres added to every height (overrides georef.height_offset)");
    sub->add_option("--vertical", vertical, "datum of the input's heights: ellipsoidal or egm96 (overrides "
                                            "georef.vertical)")->check(CLI::IsMember({"ellipsoidal", "egm96"}));
  }
  /// False with `error` when --origin does not parse.
  bool apply(GeorefOptions& g, std::string& error) const {
    if (!srs.empty()) {
      std::error_code ec;
      g.srs = fs::is_regular_file(srs, ec) ? fs::absolute(srs).string() : srs;
    }
    if (!origin.empty()) {
      std::array<double, 3> o{};
      if (!parseOriginLatLonH(origin, o)) {
        error = "--origin '" + origin + "': expected LAT,LON,H (WGS84 degrees, metres)";
        return false;
      }
      g.origin = o;
    }
    if (heightOffset) g.heightOffset = *heightOffset;
    if (!vertical.empty()) g.vertical = vertical;
    return true;
  }
};
GeorefFlags buildGeoref, convertGeoref;

int cmdBuild(const std::string& configPath, const std::string& input, const std::string& output,
             const std::string& memory, unsigned threads, const std::string& trace, bool verbose, bool force,
             bool repair) {
  auto log = makeLogger(verbose);
  RunConfig cfg;
  try {
    if (!configPath.empty()) {
      cfg = loadConfig(configPath);
      if (!input.empty()) cfg.input = fs::weakly_canonical(fs::absolute(input)).string();
      if (!output.empty()) {
        cfg.output = fs::weakly_canonical(fs::absolute(output)).string();
        cfg.store = (fs::path(cfg.output) / ".store").string();
        cfg.report = (fs::path(cfg.output) / "report.json").string();
      }
    } else {
      if (input.empty() || output.empty()) {
        std::cerr << "citylod build: give a config file, or INPUT and OUTPUT\n";
        return 2;
      }
      std::string yaml = "input: '" + fs::weakly_canonical(fs::absolute(input)).string() + "'\noutput: '" + fs::weakly_canonical(fs::absolute(output)).string() + "'\n";
      cfg = parseConfig(yaml, "<command line>", "");
    }
    if (!memory.empty()) cfg.budget.memoryBytes = parseByteSize(memory);
    if (threads) cfg.budget.threads = threads;
    if (!trace.empty()) cfg.trace = fs::absolute(trace).string();
    if (std::string why; !buildGeoref.apply(cfg.ingest.georef, why)) throw ConfigError(why);
  } catch (const ConfigError& e) {
    log->error("{}", e.what());
    return 2;
  }
  try {
    BuildScope scope;
    scope.force = force;
    scope.repair = repair;
    const BuildSummary s = runBuild(cfg, log, scope);
    if (s.workItems == 0 && s.ok)
      log->info("nothing to do: {} is up to date (every phase's records match the config and the inputs)",
                fs::path(s.tilesetPath).parent_path().string());
    log->info("{} tiles, {} failed; {} nodes in {} levels", s.tiles, s.failedTiles, s.nodes, s.levels);
    std::cout << "tileset: " << s.tilesetPath << "\nreport:  " << s.reportPath << "\n";
    std::cout << "view it: citylod serve " << fs::path(s.tilesetPath).parent_path().string()
              << "   (then open http://127.0.0.1:8080/)\n";
    return s.ok ? 0 : 1;
  } catch (const ConfigError& e) {
    log->error("{}", e.what());  // the input as a whole is unusable (unreadable, bad metadata.xml / SRS)
    return 2;
  } catch (const StoreDamaged& e) {
    log->error("{}", e.what());  // "store damaged at <database>/<key> (<what>) in '<store>': rerun with --repair"
    return 3;
  } catch (const StoreError& e) {
    log->error("store: {} (the run can be resumed once this is fixed)", e.what());
    return 3;
  } catch (const std::exception& e) {
    log->error("{}", e.what());
    return 3;
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"citylod: city-scale photogrammetry meshes to streaming OGC 3D Tiles"};
  app.set_version_flag("--version", std::string("citylod ") + CITYLOD_VERSION);
  app.require_subcommand(1);
  bool verbose = false;
  app.add_flag("-v,--verbose", verbose, "debug logging");

  std::string config, input, output, memory, trace;
  unsigned threads = 0;
  auto* build = app.add_subcommand("build", "rebuild the LOD pyramid of a production as 3D Tiles");
  build->add_option("-c,--config", config, "run config (YAML); see configs/")->check(CLI::ExistingFile);
  build->add_option("input", input, "production folder, .ply or tileset.json (overrides the config)");
  build->add_option("output", output, "output folder (overrides the config)");
  build->add_option("--memory", memory, "byte budget, e.g. 2GiB (overrides budget.memory)");
  build->add_option("--threads", threads, "worker threads (overrides budget.threads)");
  build->add_option("--trace", trace, "write a Chrome-trace JSON of every work item");
  bool buildForce = false;
  build->add_flag("--force", buildForce,
                  "start the output folder fresh: remove its store, tiles, tileset.json and report first (also when "
                  "it holds another input's build)");
  bool buildRepair = false;
  build->add_flag("--repair", buildRepair,
                  "check every record of the store first; drop damaged ones with the nodes they belong to, which are "
                  "then built again (after \"store damaged at ...\", exit 3)");
  std::string buildManifest;
  int buildJobId = -1;
  build->add_option("--manifest", buildManifest, "a planned build's manifest.json (citylod plan): build one part of it, as build-job does")
      ->check(CLI::ExistingFile);
  build->add_option("--job", buildJobId, "with --manifest: the part 0..N-1 (default: $SLURM_ARRAY_TASK_ID)");
  buildGeoref.add(build);

  std::string convIn, convOut;
  bool convB3dm = false;
  auto* convert = app.add_subcommand("convert", "write a ContextCapture OSGB pyramid's own levels as 3D Tiles, as is");
  convert->add_option("input", convIn, "ContextCapture OSGB production folder")->required();
  convert->add_option("output", convOut, "output folder")->required();
  convert->add_flag("--b3dm", convB3dm, "write 3D Tiles 1.0 .b3dm contents");
  convertGeoref.add(convert);

  SynthOptions synth;
  std::string synthOut;
  auto* syn = app.add_subcommand("synth", "write a deterministic synthetic textured city (OBJ tile folders)");
  syn->add_option("output", synthOut, "output folder")->required();
  syn->add_option("--tiles-x", synth.tilesX, "tiles east-west");
  syn->add_option("--tiles-y", synth.tilesY, "tiles north-south");
  syn->add_option("--tile-size", synth.tileSize, "tile side, metres");
  syn->add_option("--ground-cells", synth.groundCells, "ground grid cells per tile side");
  syn->add_option("--texture-size", synth.textureSize, "atlas side, pixels");
  syn->add_option("--buildings", synth.buildingsPerTile, "buildings per tile");
  syn->add_option("--seed", synth.seed, "random seed");
  syn->add_option("--colour-drift", synth.colourDrift, "per-tile colour drift 0..1");

  std::string inspectPath;
  bool inspectJson = false;
  auto* insp = app.add_subcommand("inspect", "levels, nodes, triangles, texels and bytes per level");
  insp->add_option("path", inspectPath, "an input production or an output tileset.json/folder")->required();
  insp->add_flag("--json", inspectJson, "print JSON");
  InspectOptions inspectOpt;
  insp->add_flag("--check-error", inspectOpt.checkError,
                 "tilesets: per node, declared geometricError vs sampled Hausdorff to the leaves below; "
                 "exit 1 if any is dishonest or larger than its parent's");
  insp->add_option("--error-samples", inspectOpt.errorSamples, "area samples per node and direction (--check-error)")
      ->capture_default_str();

  std::string checkPath, decodedTo;
  auto* chk = app.add_subcommand("check", "check a tileset against the 3D Tiles 1.1 rules");
  chk->add_option("tileset", checkPath, "tileset.json")->required();
  chk->add_option("--write-decoded", decodedTo, "write Draco-decoded twins of every glb here (for gltf-validator)");

  std::string serveDir;
  citylod::serve::ServeOptions serveOpts;
  auto* srv = app.add_subcommand("serve", "serve a tileset and the web viewer on http (loopback unless --host says otherwise)");
  srv->add_option("tileset", serveDir, "output folder holding tileset.json")->required()->check(CLI::ExistingDirectory);
  srv->add_option("--host", serveOpts.host, "address to bind; 0.0.0.0 exposes the tileset to the network")->capture_default_str();
  srv->add_option("--port", serveOpts.port, "TCP port; 0 picks a free one")->check(CLI::Range(0, 65535))->capture_default_str();
  srv->add_option("--viewer-dir", serveOpts.viewerDir, "viewer folder (default: the source tree's tools/viewer)");
  srv->add_option("--node-modules", serveOpts.nodeModulesDir, "npm node_modules folder (default: the source tree's)");
  srv->add_flag("--log-requests", serveOpts.logRequests, "log each request to stderr");

  std::string seamsIn, seamsAgainst, seamsJson;
  auto* seams = app.add_subcommand("seams", "seam colour (CIEDE2000) across tile borders; interior detail vs an original");
  seams->add_option("input", seamsIn, "production, .ply or tileset.json")->required();
  seams->add_option("--against", seamsAgainst, "original input: per-tile high-pass SSIM");
  seams->add_option("--json", seamsJson, "write the JSON report here");

  std::string crIn, crJson;
  citylod::cracks::CracksOptions crOpt;
  bool crNoErr = false;
  auto* cr = app.add_subcommand("cracks", "border vertices without a twin per level; geometric-error honesty");
  cr->add_option("tileset", crIn, "tileset.json")->required();
  cr->add_option("--json", crJson, "write the JSON report here");
  cr->add_option("--tolerance", crOpt.matchTolerance, "twin distance beyond Draco quantization, metres")->capture_default_str();
  cr->add_flag("--no-check-error", crNoErr, "skip the Hausdorff geometric-error check");

  // Subcommands defined in their own files (commands.h), in name order.
  auto registered = citylod::cli::registeredCommands();
  std::sort(registered.begin(), registered.end(), [](const auto& a, const auto& b) { return a.name < b.name; });
  std::vector<std::pair<CLI::App*, citylod::cli::Action>> actions;
  for (const auto& c : registered) {
    CLI::App* sub = app.add_subcommand(c.name, c.help);
    actions.emplace_back(sub, c.setup(*sub));
  }

  // Every command-line error exits 2 (README "Exit codes"), not CLI11's own codes (104-109);
  // --help and --version exit 0.
  try {
    app.parse(argc, argv);
  } catch (const CLI::Success& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return 2;
  }

  for (auto& [sub, action] : actions)
    if (*sub) return action();

  if (*cr) {
    crOpt.checkError = !crNoErr;
    const auto r = citylod::cracks::runCracks(crIn, crOpt);
    std::cout << r.text;
    if (!crJson.empty()) std::ofstream(crJson) << r.json.dump(2) << "\n";
    return r.exitCode;
  }

  if (*seams) {
    const auto r = citylod::seams::runSeams(seamsIn, seamsAgainst);
    std::cout << r.text;
    if (!seamsJson.empty()) std::ofstream(seamsJson) << r.json.dump(2) << "\n";
    return r.exitCode;
  }

  if (*srv) return citylod::serve::serve(serveDir, serveOpts);

  if (*build) {
    if (!buildManifest.empty()) {  // citylod build [-c CONFIG] --manifest M --job K: one part
      if (!input.empty() || !output.empty() || !trace.empty() || buildForce || buildRepair) {
        std::cerr << "citylod build --manifest: input, output and --trace come from the manifest (and --force and --repair are for a whole build)\n";
        return 2;
      }
      return citylod::cli::buildJob({config, buildManifest, memory, buildJobId, threads, verbose});
    }
    if (buildJobId >= 0) {
      std::cerr << "citylod build --job needs --manifest (the plan's manifest.json)\n";
      return 2;
    }
    return cmdBuild(config, input, output, memory, threads, trace, verbose, buildForce, buildRepair);
  }
  if (*convert) {
    auto log = makeLogger(verbose);
    try {
      ConvertOptions co;
      co.exportOptions.b3dm = convB3dm;
      if (std::string why; !convertGeoref.apply(co.georef, why)) {
        log->error("{}", why);
        return 2;
      }
      const auto s = convertAsIs(convIn, convOut, co, log);
      std::cout << "tileset: " << s.tilesetPath << "\n";
      return s.ok ? 0 : 1;
    } catch (const std::invalid_argument& e) {
      log->error("{}", e.what());  // the input as a whole is unusable (no georeference, bad metadata.xml)
      return 2;
    } catch (const std::exception& e) {
      log->error("{}", e.what());
      return 3;
    }
  }
  if (*syn) {
    const Diagnostics d = synthesizeCity(synthOut, synth);
    std::cerr << d.summary();
    if (d.hasErrors()) return 1;
    std::cout << "synthetic city: " << synthOut << "\n";
    return 0;
  }
  if (*insp) {
    try {
      const InspectReport r = inspectAny(inspectPath, inspectOpt);
      std::cout << (inspectJson ? r.json.dump(2) + "\n" : r.text);
      return r.exitCode;
    } catch (const std::exception& e) {
      std::cerr << "citylod inspect: " << e.what() << "\n";
      return 1;
    }
  }
  if (*chk) {
    TilesetCheckOptions o;
    o.writeDecodedTo = decodedTo;
    const auto r = checkTileset(checkPath, o);
    std::cout << r.diagnostics.summary();
    std::cout << checkPath << ": " << r.tiles << " tiles, " << r.contents << " contents, " << r.triangles
              << " triangles, depth " << r.depth << ": " << (r.diagnostics.hasErrors() ? "FAILED" : "ok") << "\n";
    return r.diagnostics.hasErrors() ? 1 : 0;
  }
  return 0;
}
