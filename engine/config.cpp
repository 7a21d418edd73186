#include "engine/config.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <sstream>

#include "engine/core/record_io.h"

namespace fs = std::filesystem;

namespace citylod {

bool RunConfig::runs(const std::string& stage) const {
  return std::find(pipeline.begin(), pipeline.end(), stage) != pipeline.end();
}

namespace {

struct Ctx {
  std::string where;
  [[noreturn]] void fail(const YAML::Node& n, const std::string& path, const std::string& msg) const {
    std::ostringstream o;
    o << where;
    if (n.IsDefined() && n.Mark().line >= 0) o << ":" << n.Mark().line + 1 << ":" << n.Mark().column + 1;
    o << ": " << path << ": " << msg;
    throw ConfigError(o.str());
  }
};

/// A mapping whose keys are checked: every key must be read once, unknown keys are errors.
class Section {
 public:
  Section(const Ctx& ctx, YAML::Node node, std::string path) : ctx_(ctx), node_(std::move(node)), path_(std::move(path)) {
    if (node_.IsDefined() && !node_.IsNull() && !node_.IsMap()) ctx_.fail(node_, path_, "expected a mapping");
  }
  template <class T>
  void get(const std::string& key, T& out) {
    known_.insert(key);
    if (!node_.IsDefined() || node_.IsNull()) return;
    YAML::Node v = node_[key];
    if (!v.IsDefined() || v.IsNull()) return;
    try {
      out = v.as<T>();
    } catch (const YAML::Exception&) {
      ctx_.fail(v, sub(key), std::string("expected ") + typeName<T>() + ", got '" + (v.IsScalar() ? v.Scalar() : "a collection") + "'");
    }
  }
  void getBytes(const std::string& key, std::size_t& out) {
    std::string s;
    get(key, s);
    if (s.empty()) return;
    try {
      out = parseByteSize(s);
    } catch (const ConfigError& e) {
      ctx_.fail(node_[key], sub(key), e.what());
    }
  }
  template <class T>
  void check(const std::string& key, const T& value, bool ok, const std::string& msg) {
    if (!ok) ctx_.fail(node_.IsDefined() && !node_.IsNull() ? node_[key] : node_, sub(key),
                       msg + " (got " + toString(value) + ")");
  }
  void oneOf(const std::string& key, const std::string& value, std::initializer_list<const char*> allowed) {
    for (const char* a : allowed)
      if (value == a) return;
    std::string list;
    for (const char* a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
    check(key, value, false, "must be one of " + list);
  }
  YAML::Node child(const std::string& key) {
    known_.insert(key);
    if (!node_.IsDefined() || node_.IsNull()) return YAML::Node();
    return node_[key];
  }
  std::string sub(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
  void finish() {
    if (!node_.IsDefined() || node_.IsNull()) return;
    for (const auto& kv : node_) {
      const auto k = kv.first.as<std::string>();
      if (!known_.count(k)) {
        std::string list;
        for (const auto& s : known_) list += (list.empty() ? "" : ", ") + s;
        ctx_.fail(kv.first, sub(k), "unknown key (known here: " + list + ")");
      }
    }
  }

 private:
  template <class T>
  static const char* typeName() {
    if constexpr (std::is_same_v<T, bool>) return "true or false";
    else if constexpr (std::is_integral_v<T>) return "an integer";
    else if constexpr (std::is_floating_point_v<T>) return "a number";
    else if constexpr (std::is_same_v<T, std::string>) return "a string";
    else return "a list";
  }
  template <class T>
  static std::string toString(const T& v) {
    std::ostringstream o;
    o << v;
    return o.str();
  }
  const Ctx& ctx_;
  YAML::Node node_;
  std::string path_;
  std::set<std::string> known_;
};

const char* colourModelName(colour::GraphOptions::Model m) {
  switch (m) {
    case colour::GraphOptions::Model::LabGainOffset: return "lab";
    case colour::GraphOptions::Model::LogRgb: return "log_rgb";
    default: return "auto";
  }
}

std::string resolvePath(const std::string& p, const std::string& baseDir) {
  if (p.empty() || baseDir.empty()) return p;
  fs::path path(p);
  if (path.is_absolute()) return p;
  return (fs::path(baseDir) / path).lexically_normal().string();
}

}  // namespace

std::size_t parseByteSize(const std::string& text) {
  std::string s = text;
  s.erase(std::remove_if(s.begin(), s.end(), ::isspace), s.end());
  std::size_t pos = 0;
  double v = 0;
  try {
    v = std::stod(s, &pos);
  } catch (...) {
    throw ConfigError("'" + text + "' is not a byte size (examples: 2GiB, 512MiB, 1000000)");
  }
  std::string unit = s.substr(pos);
  std::transform(unit.begin(), unit.end(), unit.begin(), ::tolower);
  static const std::map<std::string, double> units = {
      {"", 1}, {"b", 1}, {"k", 1024.0}, {"kb", 1e3}, {"kib", 1024.0}, {"m", 1048576.0}, {"mb", 1e6},
      {"mib", 1048576.0}, {"g", 1073741824.0}, {"gb", 1e9}, {"gib", 1073741824.0},
      {"t", 1099511627776.0}, {"tb", 1e12}, {"tib", 1099511627776.0}};
  auto it = units.find(unit);
  if (it == units.end() || !(v > 0) || !std::isfinite(v))
    throw ConfigError("'" + text + "' is not a byte size (examples: 2GiB, 512MiB, 1000000)");
  return std::size_t(v * it->second);
}

RunConfig parseConfig(const std::string& text, const std::string& where, const std::string& baseDir) {
  Ctx ctx{where};
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    throw ConfigError(where + ":" + std::to_string(e.mark.line + 1) + ":" + std::to_string(e.mark.column + 1) +
                      ": YAML syntax error: " + e.msg);
  }
  RunConfig c;
  c.sourceFile = where;
  Section top(ctx, root, "");
  top.get("input", c.input);
  top.get("output", c.output);
  top.get("store", c.store);
  top.get("report", c.report);
  top.get("trace", c.trace);
  std::string onError = "continue";
  top.get("on_error", onError);
  top.oneOf("on_error", onError, {"continue", "stop"});
  c.stopOnError = onError == "stop";
  top.get("pipeline", c.pipeline);
  for (const auto& s : c.pipeline) top.oneOf("pipeline", s, {"ingest", "colour", "lod", "export"});
  if (c.pipeline.empty()) top.check("pipeline", std::string("[]"), false, "must name at least one stage");

  Section budget(ctx, top.child("budget"), "budget");
  budget.getBytes("memory", c.budget.memoryBytes);
  budget.get("threads", c.budget.threads);
  budget.check("memory", c.budget.memoryBytes, c.budget.memoryBytes >= (16u << 20), "must be at least 16MiB");
  budget.check("threads", c.budget.threads, c.budget.threads <= 1024, "must be 0 (all cores) .. 1024");
  budget.finish();

  Section ing(ctx, top.child("ingest"), "ingest");
  ing.get("format", c.ingest.format);
  ing.oneOf("format", c.ingest.format, {"auto", "osgb", "obj", "ply", "3dtiles"});
  ing.get("max_texture_size", c.ingest.maxTextureSize);
  ing.check("max_texture_size", c.ingest.maxTextureSize, c.ingest.maxTextureSize >= 16, "must be at least 16");
  ing.get("weld_tolerance", c.ingest.weldTolerance);
  ing.check("weld_tolerance", c.ingest.weldTolerance, c.ingest.weldTolerance >= 0, "must be >= 0");
  ing.get("double_sided", c.ingest.doubleSided);
  ing.oneOf("double_sided", c.ingest.doubleSided, {"auto", "true", "false"});
  ing.get("fill_padding", c.ingest.fillPadding);
  ing.get("jpeg_quality", c.ingest.jpegQuality);
  ing.check("jpeg_quality", c.ingest.jpegQuality, c.ingest.jpegQuality >= 1 && c.ingest.jpegQuality <= 100, "must be 1..100");
  ing.finish();

  Section lod(ctx, top.child("lod"), "lod");
  lod.get("texture", c.lod.texture);
  lod.oneOf("texture", c.lod.texture, {"downscale", "rebuild"});
  // A number, or a list from the finest level up (the last entry holds for the levels above).
  const YAML::Node tr = lod.child("target_ratio");
  if (tr.IsDefined() && tr.IsSequence()) {
    lod.get("target_ratio", c.lod.targetRatioByHeight);
    lod.check("target_ratio", std::string("[]"), !c.lod.targetRatioByHeight.empty(), "must list at least one ratio");
    for (double r : c.lod.targetRatioByHeight) lod.check("target_ratio", r, r > 0 && r <= 1, "every ratio must be in (0, 1]");
    // Canonical form: the trailing entries equal to the last one are the "every level above".
    c.lod.targetRatio = c.lod.targetRatioByHeight.back();
    while (!c.lod.targetRatioByHeight.empty() && c.lod.targetRatioByHeight.back() == c.lod.targetRatio)
      c.lod.targetRatioByHeight.pop_back();
  } else if (tr.IsDefined() && !tr.IsNull()) {  // one number: every level
    c.lod.targetRatioByHeight.clear();
    lod.get("target_ratio", c.lod.targetRatio);
    lod.check("target_ratio", c.lod.targetRatio, c.lod.targetRatio > 0 && c.lod.targetRatio <= 1, "must be in (0, 1]");
  }
  lod.get("keep_pieces_below", c.lod.keepPiecesBelow);
  lod.get("max_atlas_size", c.lod.maxAtlasSize);
  lod.check("max_atlas_size", c.lod.maxAtlasSize, c.lod.maxAtlasSize >= 64 && c.lod.maxAtlasSize <= 16384,
            "must be 64 .. 16384");
  lod.get("border_tolerance", c.lod.borderTolerance);
  lod.check("border_tolerance", c.lod.borderTolerance, c.lod.borderTolerance >= 0, "must be >= 0");
  lod.get("max_error_fraction", c.lod.maxErrorFraction);
  lod.check("max_error_fraction", c.lod.maxErrorFraction, c.lod.maxErrorFraction > 0 && c.lod.maxErrorFraction <= 1,
            "must be in (0, 1]");
  lod.get("jpeg_quality", c.lod.jpegQuality);
  lod.check("jpeg_quality", c.lod.jpegQuality, c.lod.jpegQuality >= 1 && c.lod.jpegQuality <= 100, "must be 1 .. 100");
  lod.get("packer", c.lod.packer);
  lod.oneOf("packer", c.lod.packer, {"atlas", "shelf"});
  lod.get("reuse_source_uv", c.lod.reuseSourceUv);
  lod.get("charts", c.lod.charts);
  lod.oneOf("charts", c.lod.charts, {"source", "grow"});
  lod.get("bake_taps", c.lod.bakeTaps);
  lod.get("texel_density_ratio", c.lod.texelDensityRatio);
  lod.check("texel_density_ratio", c.lod.texelDensityRatio, c.lod.texelDensityRatio >= 0.25 && c.lod.texelDensityRatio <= 1,
            "must be in [0.25, 1]");
  lod.check("bake_taps", c.lod.bakeTaps, c.lod.bakeTaps >= 1 && c.lod.bakeTaps <= 8, "must be 1 .. 8");
  lod.get("pack_queue", c.lod.packQueue);
  lod.oneOf("pack_queue", c.lod.packQueue, {"auto", "on", "off"});
  lod.finish();

  Section st(ctx, top.child("stitch"), "stitch");
  st.get("enabled", c.stitch.enabled);
  st.get("tolerance", c.stitch.tolerance);
  st.check("tolerance", c.stitch.tolerance, c.stitch.tolerance > 0 && c.stitch.tolerance <= 10, "must be in (0, 10] (metres)");
  st.get("snap", c.stitch.snap);
  st.check("snap", c.stitch.snap, c.stitch.snap >= 0 && c.stitch.snap <= 10, "must be 0 .. 10 (metres)");
  st.finish();

  Section col(ctx, top.child("colour"), "colour");
  col.get("enabled", c.colour.enabled);
  col.get("strength", c.colour.field.strength);
  col.check("strength", c.colour.field.strength, c.colour.field.strength >= 0 && c.colour.field.strength <= 1, "must be 0 .. 1");
  col.get("smoothness", c.colour.field.falloff);
  col.check("smoothness", c.colour.field.falloff, c.colour.field.falloff >= 0, "must be >= 0 (metres; 0 = a quarter of the tile)");
  col.get("tolerance", c.colour.border.tolerance);
  col.check("tolerance", c.colour.border.tolerance, c.colour.border.tolerance > 0 && c.colour.border.tolerance <= 10,
            "must be in (0, 10] metres");
  col.get("gain_weight", c.colour.graph.gainWeight);
  col.check("gain_weight", c.colour.graph.gainWeight, c.colour.graph.gainWeight > 0, "must be > 0");
  col.get("data_weight", c.colour.field.dataWeight);
  col.check("data_weight", c.colour.field.dataWeight, c.colour.field.dataWeight > 0, "must be > 0");
  col.get("splat_sigma", c.colour.apply.splatSigma);
  col.check("splat_sigma", c.colour.apply.splatSigma, c.colour.apply.splatSigma >= 0 && c.colour.apply.splatSigma <= 16,
            "must be 0 .. 16 texels");
  col.get("jpeg_quality", c.colour.apply.jpegQuality);
  col.check("jpeg_quality", c.colour.apply.jpegQuality, c.colour.apply.jpegQuality >= 1 && c.colour.apply.jpegQuality <= 100,
            "must be 1 .. 100");
  {
    std::string model = colourModelName(c.colour.graph.model);
    col.get("model", model);
    col.oneOf("model", model, {"auto", "lab", "log_rgb"});
    c.colour.graph.model = model == "lab"       ? colour::GraphOptions::Model::LabGainOffset
                           : model == "log_rgb" ? colour::GraphOptions::Model::LogRgb
                                                : colour::GraphOptions::Model::Auto;
  }
  col.get("gamma_weight", c.colour.graph.logGainWeight);
  col.check("gamma_weight", c.colour.graph.logGainWeight,
            c.colour.graph.logGainWeight > 0 && std::isfinite(c.colour.graph.logGainWeight), "must be > 0");
  col.get("band_texels", c.colour.apply.bandTexels);
  col.check("band_texels", c.colour.apply.bandTexels, c.colour.apply.bandTexels >= -1 && c.colour.apply.bandTexels <= 32,
            "must be -1 (off: splats) .. 32 texels");
  col.get("band_data_weight", c.colour.apply.bandDataWeight);
  col.check("band_data_weight", c.colour.apply.bandDataWeight,
            c.colour.apply.bandDataWeight > 0 && std::isfinite(c.colour.apply.bandDataWeight), "must be > 0");
  col.get("band_screening", c.colour.apply.bandScreening);
  col.check("band_screening", c.colour.apply.bandScreening,
            c.colour.apply.bandScreening > 0 && std::isfinite(c.colour.apply.bandScreening), "must be > 0");
  col.finish();

  Section ex(ctx, top.child("export"), "export");
  ex.get("image_format", c.exportOptions.imageFormat);
  ex.oneOf("image_format", c.exportOptions.imageFormat, {"jpeg", "webp"});
  ex.get("jpeg_quality", c.exportOptions.jpegQuality);
  ex.check("jpeg_quality", c.exportOptions.jpegQuality,
           c.exportOptions.jpegQuality >= 1 && c.exportOptions.jpegQuality <= 100, "must be 1 .. 100");
  ex.get("webp_quality", c.exportOptions.webpQuality);
  ex.check("webp_quality", c.exportOptions.webpQuality,
           c.exportOptions.webpQuality >= 1 && c.exportOptions.webpQuality <= 100, "must be 1 .. 100");
  ex.get("draco", c.exportOptions.draco);
  ex.get("position_bits", c.exportOptions.dracoPositionBits);
  ex.check("position_bits", c.exportOptions.dracoPositionBits,
           c.exportOptions.dracoPositionBits >= 8 && c.exportOptions.dracoPositionBits <= 30, "must be 8 .. 30");
  ex.get("texcoord_bits", c.exportOptions.dracoTexcoordBits);
  ex.check("texcoord_bits", c.exportOptions.dracoTexcoordBits,
           c.exportOptions.dracoTexcoordBits >= 8 && c.exportOptions.dracoTexcoordBits <= 30, "must be 8 .. 30");
  ex.get("draco_speed", c.exportOptions.dracoSpeed);
  ex.check("draco_speed", c.exportOptions.dracoSpeed,
           c.exportOptions.dracoSpeed >= 0 && c.exportOptions.dracoSpeed <= 10, "must be 0 .. 10");
  ex.get("b3dm", c.exportOptions.b3dm);
  ex.finish();

  Section mg(ctx, top.child("merge"), "merge");
  mg.get("enabled", c.merge.enabled);
  auto bytesOrZero = [&](const char* key, std::uint64_t& out) {
    std::string s;
    mg.get(key, s);
    if (s == "0") {
      out = 0;
    } else {
      std::size_t v = std::size_t(out);
      mg.getBytes(key, v);
      out = v;
    }
  };
  bytesOrZero("min_bytes", c.merge.minBytes);
  mg.get("max_ratio", c.merge.maxRatio);
  mg.check("max_ratio", c.merge.maxRatio, c.merge.maxRatio > 0 && std::isfinite(c.merge.maxRatio), "must be > 0");
  bytesOrZero("max_tile_bytes", c.merge.maxTileBytes);
  mg.finish();
  top.finish();

  if (c.input.empty()) throw ConfigError(where + ": input: required (the production to process)");
  if (c.output.empty()) throw ConfigError(where + ": output: required (the folder to write the tileset to)");
  c.input = resolvePath(c.input, baseDir);
  c.output = resolvePath(c.output, baseDir);
  c.store = c.store.empty() ? (fs::path(c.output) / ".store").string() : resolvePath(c.store, baseDir);
  c.report = c.report.empty() ? (fs::path(c.output) / "report.json").string() : resolvePath(c.report, baseDir);
  c.trace = resolvePath(c.trace, baseDir);
  return c;
}

RunConfig loadConfig(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ConfigError(path + ": cannot open the config file");
  std::stringstream ss;
  ss << in.rdbuf();
  auto base = fs::absolute(fs::path(path)).parent_path().string();
  return parseConfig(ss.str(), path, base);
}

std::string resolvedConfigYaml(const RunConfig& c) {
  YAML::Emitter e;
  e << YAML::BeginMap;
  e << YAML::Key << "input" << YAML::Value << c.input;
  e << YAML::Key << "output" << YAML::Value << c.output;
  e << YAML::Key << "store" << YAML::Value << c.store;
  e << YAML::Key << "report" << YAML::Value << c.report;
  if (!c.trace.empty()) e << YAML::Key << "trace" << YAML::Value << c.trace;
  e << YAML::Key << "on_error" << YAML::Value << (c.stopOnError ? "stop" : "continue");
  e << YAML::Key << "pipeline" << YAML::Value << YAML::Flow << c.pipeline;
  e << YAML::Key << "budget" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "memory" << YAML::Value << std::to_string(c.budget.memoryBytes);
  e << YAML::Key << "threads" << YAML::Value << c.budget.threads;
  e << YAML::EndMap;
  e << YAML::Key << "ingest" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "format" << YAML::Value << c.ingest.format;
  e << YAML::Key << "max_texture_size" << YAML::Value << c.ingest.maxTextureSize;
  e << YAML::Key << "weld_tolerance" << YAML::Value << c.ingest.weldTolerance;
  e << YAML::Key << "double_sided" << YAML::Value << c.ingest.doubleSided;
  e << YAML::Key << "fill_padding" << YAML::Value << c.ingest.fillPadding;
  e << YAML::Key << "jpeg_quality" << YAML::Value << c.ingest.jpegQuality;
  e << YAML::EndMap;
  e << YAML::Key << "lod" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "texture" << YAML::Value << c.lod.texture;
  if (c.lod.targetRatioByHeight.empty()) {
    e << YAML::Key << "target_ratio" << YAML::Value << c.lod.targetRatio;
  } else {
    std::vector<double> ratios = c.lod.targetRatioByHeight;
    ratios.push_back(c.lod.targetRatio);
    e << YAML::Key << "target_ratio" << YAML::Value << YAML::Flow << ratios;
  }
  e << YAML::Key << "keep_pieces_below" << YAML::Value << c.lod.keepPiecesBelow;
  e << YAML::Key << "max_atlas_size" << YAML::Value << c.lod.maxAtlasSize;
  e << YAML::Key << "border_tolerance" << YAML::Value << c.lod.borderTolerance;
  e << YAML::Key << "max_error_fraction" << YAML::Value << c.lod.maxErrorFraction;
  e << YAML::Key << "jpeg_quality" << YAML::Value << c.lod.jpegQuality;
  e << YAML::Key << "packer" << YAML::Value << c.lod.packer;
  e << YAML::Key << "reuse_source_uv" << YAML::Value << c.lod.reuseSourceUv;
  e << YAML::Key << "charts" << YAML::Value << c.lod.charts;
  e << YAML::Key << "bake_taps" << YAML::Value << c.lod.bakeTaps;
  e << YAML::Key << "texel_density_ratio" << YAML::Value << c.lod.texelDensityRatio;
  e << YAML::Key << "pack_queue" << YAML::Value << c.lod.packQueue;
  e << YAML::EndMap;
  e << YAML::Key << "stitch" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "enabled" << YAML::Value << c.stitch.enabled;
  e << YAML::Key << "tolerance" << YAML::Value << c.stitch.tolerance;
  e << YAML::Key << "snap" << YAML::Value << c.stitch.snap;
  e << YAML::EndMap;
  e << YAML::Key << "colour" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "enabled" << YAML::Value << c.colour.enabled;
  e << YAML::Key << "strength" << YAML::Value << c.colour.field.strength;
  e << YAML::Key << "smoothness" << YAML::Value << c.colour.field.falloff;
  e << YAML::Key << "tolerance" << YAML::Value << c.colour.border.tolerance;
  e << YAML::Key << "gain_weight" << YAML::Value << c.colour.graph.gainWeight;
  e << YAML::Key << "data_weight" << YAML::Value << c.colour.field.dataWeight;
  e << YAML::Key << "splat_sigma" << YAML::Value << c.colour.apply.splatSigma;
  e << YAML::Key << "jpeg_quality" << YAML::Value << c.colour.apply.jpegQuality;
  e << YAML::Key << "model" << YAML::Value << colourModelName(c.colour.graph.model);
  e << YAML::Key << "gamma_weight" << YAML::Value << c.colour.graph.logGainWeight;
  e << YAML::Key << "band_texels" << YAML::Value << c.colour.apply.bandTexels;
  e << YAML::Key << "band_data_weight" << YAML::Value << c.colour.apply.bandDataWeight;
  e << YAML::Key << "band_screening" << YAML::Value << c.colour.apply.bandScreening;
  e << YAML::EndMap;
  e << YAML::Key << "export" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "image_format" << YAML::Value << c.exportOptions.imageFormat;
  e << YAML::Key << "jpeg_quality" << YAML::Value << c.exportOptions.jpegQuality;
  e << YAML::Key << "webp_quality" << YAML::Value << c.exportOptions.webpQuality;
  e << YAML::Key << "draco" << YAML::Value << c.exportOptions.draco;
  e << YAML::Key << "position_bits" << YAML::Value << c.exportOptions.dracoPositionBits;
  e << YAML::Key << "texcoord_bits" << YAML::Value << c.exportOptions.dracoTexcoordBits;
  e << YAML::Key << "draco_speed" << YAML::Value << c.exportOptions.dracoSpeed;
  e << YAML::Key << "b3dm" << YAML::Value << c.exportOptions.b3dm;
  e << YAML::EndMap;
  e << YAML::Key << "merge" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "enabled" << YAML::Value << c.merge.enabled;
  e << YAML::Key << "min_bytes" << YAML::Value << std::to_string(c.merge.minBytes);
  e << YAML::Key << "max_ratio" << YAML::Value << c.merge.maxRatio;
  e << YAML::Key << "max_tile_bytes" << YAML::Value << std::to_string(c.merge.maxTileBytes);
  e << YAML::EndMap;
  e << YAML::EndMap;
  return std::string(e.c_str()) + "\n";
}

std::string stageConfigHash(const RunConfig& c, const std::string& stage) {
  // FNV-1a over the options the stage's output depends on (and those of the stages before it).
  std::ostringstream o;
  o.precision(17);
  o << "input=" << c.input << ";format=" << c.ingest.format << ";maxtex=" << c.ingest.maxTextureSize
    << ";weld=" << c.ingest.weldTolerance;
  if (c.ingest.doubleSided != "auto") o << ";sides=" << c.ingest.doubleSided;  // auto: the hash of before the key
  if (c.ingest.fillPadding) o << ";pad=" << c.ingest.jpegQuality;  // off: the hash of before the key
  if (stage != "ingest" && (stage == "colour" || c.runs("colour"))) {
    const auto& k = c.colour;
    o << ";colour=v" << colour::kColourAlgorithmVersion << "," << k.enabled << "," << k.field.strength << "," << k.field.falloff << "," << k.border.tolerance << ","
      << k.graph.gainWeight << "," << k.field.dataWeight << "," << k.apply.splatSigma << "," << k.apply.jpegQuality << ","
      << colourModelName(k.graph.model) << "," << k.graph.logGainWeight << "," << k.apply.bandTexels << ","
      << k.apply.bandDataWeight << "," << k.apply.bandScreening;
  }
  if (stage != "ingest" && stage != "colour") {
    o << ";lod=v" << kLodAlgorithmVersion << "," << c.lod.texture << "," << c.lod.targetRatio << "," << c.lod.maxAtlasSize << ","
      << c.lod.borderTolerance << "," << c.lod.maxErrorFraction << "," << c.lod.jpegQuality << "," << c.lod.packer;
    if (c.lod.reuseSourceUv) o << ",reuse_source_uv";  // off (the default): the hash of before the key
    if (c.lod.charts != "source") o << ",charts=" << c.lod.charts;  // source: the hash of before the key
    o << ",taps=" << c.lod.bakeTaps << ",density=" << c.lod.texelDensityRatio;
    for (double r : c.lod.targetRatioByHeight) o << ",ratio=" << r;
    o << ",pieces=" << c.lod.keepPiecesBelow;
    if (c.stitch.enabled)  // the leaves the parents are built from (engine/stitch_phase)
      o << ";stitch=v" << stitch::kStitchAlgorithmVersion << "," << c.stitch.tolerance << "," << c.stitch.snap;
  }
  if (stage == "export") {
    const auto& x = c.exportOptions;
    o << ";export=" << x.imageFormat << "," << x.jpegQuality << "," << x.webpQuality << "," << x.draco << ","
      << x.dracoPositionBits << "," << x.dracoTexcoordBits << "," << x.dracoSpeed << "," << x.b3dm
      << ";out=" << c.output;
    o << ";merge=" << c.merge.enabled << "," << c.merge.minBytes << "," << c.merge.maxRatio << ","
      << c.merge.maxTileBytes;
  }
  return record::fnvHex(o.str());
}

}  // namespace citylod
