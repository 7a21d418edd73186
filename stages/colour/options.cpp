#include "stages/colour/options.h"

namespace citylod::colour {

namespace {

using C = ColourOptions;

bool positiveFinite(const double& v) { return v > 0 && std::isfinite(v); }

const char* modelName(GraphOptions::Model m) {
  switch (m) {
    case GraphOptions::Model::LabGainOffset: return "lab";
    case GraphOptions::Model::LogRgb: return "log_rgb";
    default: return "auto";
  }
}

OptionTable<C> makeTable() {
  OptionTable<C> t(Phase::Colour);
  t.flag("enabled", [](C& o) -> bool& { return o.enabled; },
         "off: tiles balanced by an earlier run get their original textures back");
  t.range<double>("strength", [](C& o) -> double& { return o.field.strength; }, 0, 1, "", "0.5",
                  "fraction of the correction applied (graph and field)");
  t.scalar<double>("smoothness", [](C& o) -> double& { return o.field.falloff; }, [](const double& v) { return v >= 0; },
                   "must be >= 0 (metres; 0 = a quarter of the tile)", "metres", "20",
                   "the field's screening length (`FieldOptions::falloff`), how far from a border its offset fades "
                   "out; larger = smoother, reaching further in; 0 = a quarter of the tile's larger horizontal side");
  t.scalar<double>("tolerance", [](C& o) -> double& { return o.border.tolerance; },
                   [](const double& v) { return v > 0 && v <= 10; }, "must be in (0, 10] metres", "metres", "0.2",
                   "two surface points closer than this coincide (border sampling)");
  t.scalar<double>("gain_weight", [](C& o) -> double& { return o.graph.gainWeight; }, positiveFinite, "must be > 0", "",
                   "100", "pull of each tile's gain towards 1 (large: offsets preferred, detail contrast kept)");
  t.scalar<double>("data_weight", [](C& o) -> double& { return o.field.dataWeight; }, positiveFinite, "must be > 0", "",
                   "4", "weight of a border sample against the field's smoothness");
  t.range<double>("splat_sigma", [](C& o) -> double& { return o.apply.splatSigma; }, 0, 16, "texels", "1.5",
                  "Gaussian of the border residual splats; only used when the band solve is off (`band_texels: -1`)");
  t.range<int>("jpeg_quality", [](C& o) -> int& { return o.apply.jpegQuality; }, 1, 100, "", "90",
               "re-encoding quality of corrected JPEG textures");
  t.custom(
      "model", "one of auto, lab, log_rgb", "", "", "lab",
      "graph model: `lab` (per Lab channel gain + offset), `log_rgb` (per sRGB channel gamma + log gain), `auto` "
      "(`log_rgb` when any border sample has colour, else `lab`) — `GraphOptions::model`",
      [](C& o, const OptionValue& v) {
        const std::string s = options_detail::one(v);
        if (s == "auto") o.graph.model = GraphOptions::Model::Auto;
        else if (s == "lab") o.graph.model = GraphOptions::Model::LabGainOffset;
        else if (s == "log_rgb") o.graph.model = GraphOptions::Model::LogRgb;
        else throw OptionValueError("must be one of auto, lab, log_rgb (got " + s + ")");
      },
      [](const C& o) { return OptionValue::scalar(modelName(o.graph.model)); });
  t.scalar<double>("gamma_weight", [](C& o) -> double& { return o.graph.logGainWeight; }, positiveFinite, "must be > 0",
                   "", "3", "`log_rgb`: pull of each gamma towards 1, relative to a border (weight 1) — "
                   "`GraphOptions::logGainWeight`");
  t.scalar<int>("band_texels", [](C& o) -> int& { return o.apply.bandTexels; },
                [](const int& v) { return v >= -1 && v <= 32; }, "must be -1 (off: splats) .. 32 texels", "texels", "-1",
                "texels the border band solve fades out over beyond the samples' footprints; -1 = no band solve, "
                "splat the residuals (`splat_sigma`) — `ApplyOptions::bandTexels`");
  t.scalar<double>("band_data_weight", [](C& o) -> double& { return o.apply.bandDataWeight; }, positiveFinite,
                   "must be > 0", "", "10",
                   "band solve: weight of a sample's fit against one texel pair's smoothness — "
                   "`ApplyOptions::bandDataWeight`");
  t.scalar<double>("band_screening", [](C& o) -> double& { return o.apply.bandScreening; }, positiveFinite,
                   "must be > 0", "", "0.5",
                   "band solve: pull of each band texel's offset towards 0 — `ApplyOptions::bandScreening`");
  return t;
}

}  // namespace

const OptionTable<ColourOptions>& colourOptionTable() {
  static const OptionTable<ColourOptions> table = makeTable();
  return table;
}

}  // namespace citylod::colour
