// ContextCapture metadata.xml and georeferencing with PROJ.
//
// metadata.xml is tiny and flat (<ModelMetadata><SRS>..</SRS><SRSOrigin>x,y,z</SRSOrigin>), so it
// is read with a small tag extractor (comments and CDATA handled, the five XML entities decoded)
// instead of pulling in an XML library.
//
// The SRS origin is located with PROJ: the CRS is built from the SRS text as a whole (a WKT's
// parameters win over its AUTHORITY code: production5 says EPSG:4547 but its central meridian is
// 113.37, not 114), axis order normalized for visualization (easting/longitude first), and the
// origin transformed to WGS84 geographic 3D (EPSG:4979). "ENU:lat,lon" needs no PROJ CRS.
#include "stages/ingest/metadata_xml.h"

#include "engine/core/mat4.h"

#include <proj.h>

#include <array>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <vector>

namespace citylod {

namespace {

std::string trim(const std::string& s) {
  std::size_t b = 0, e = s.size();
  while (b < e && std::isspace(static_cast<unsigned char>(s[b]))) ++b;
  while (e > b && std::isspace(static_cast<unsigned char>(s[e - 1]))) --e;
  return s.substr(b, e - b);
}

std::string decodeEntities(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] != '&') {
      out += s[i];
      continue;
    }
    static const std::pair<const char*, char> kEntities[] = {
        {"&lt;", '<'}, {"&gt;", '>'}, {"&amp;", '&'}, {"&quot;", '"'}, {"&apos;", '\''}};
    bool done = false;
    for (const auto& [name, ch] : kEntities) {
      const std::string n(name);
      if (s.compare(i, n.size(), n) == 0) {
        out += ch;
        i += n.size() - 1;
        done = true;
        break;
      }
    }
    if (!done) out += s[i];
  }
  return out;
}

std::string stripComments(const std::string& s) {
  std::string out;
  std::size_t pos = 0;
  for (;;) {
    const auto b = s.find("<!--", pos);
    if (b == std::string::npos) break;
    out.append(s, pos, b - pos);
    const auto e = s.find("-->", b + 4);
    if (e == std::string::npos) return out;
    pos = e + 3;
  }
  out.append(s, pos, std::string::npos);
  return out;
}

/// Text content of the first <tag ...>...</tag> (not <tagX>); false if absent.
bool tagText(const std::string& xml, const std::string& tag, std::string& text) {
  std::size_t pos = 0;
  for (;;) {
    const auto b = xml.find("<" + tag, pos);
    if (b == std::string::npos) return false;
    const std::size_t after = b + 1 + tag.size();
    if (after < xml.size() && (xml[after] == '>' || std::isspace(static_cast<unsigned char>(xml[after])))) {
      const auto gt = xml.find('>', after);
      if (gt == std::string::npos) return false;
      const auto e = xml.find("</" + tag + ">", gt + 1);
      if (e == std::string::npos) return false;
      std::string raw = xml.substr(gt + 1, e - gt - 1);
      const auto cb = raw.find("<![CDATA[");
      if (cb != std::string::npos) {
        const auto ce = raw.find("]]>", cb);
        text = trim(raw.substr(cb + 9, ce == std::string::npos ? std::string::npos : ce - cb - 9));
      } else {
        text = trim(decodeEntities(raw));
      }
      return true;
    }
    pos = after;
  }
}

/// Parses "a,b,c" (commas and/or spaces) into up to `n` doubles; returns how many were read.
std::size_t parseNumbers(const std::string& s, double* out, std::size_t n) {
  std::string t = s;
  for (auto& c : t)
    if (c == ',' || c == ';') c = ' ';
  std::istringstream in(t);
  in.imbue(std::locale::classic());
  std::size_t k = 0;
  double v;
  while (k < n && in >> v) out[k++] = v;
  return k;
}

struct CtxDeleter {
  void operator()(PJ_CONTEXT* c) const { proj_context_destroy(c); }
};
struct PjDeleter {
  void operator()(PJ* p) const { proj_destroy(p); }
};
using CtxPtr = std::unique_ptr<PJ_CONTEXT, CtxDeleter>;
using PjPtr = std::unique_ptr<PJ, PjDeleter>;

std::string projError(PJ_CONTEXT* ctx) {
  const int e = proj_context_errno(ctx);
  const char* m = e ? proj_context_errno_string(ctx, e) : nullptr;
  return m ? std::string(m) : std::string("unknown PROJ error");
}

}  // namespace

bool parseMetadataXml(const std::string& path, ProductionMetadata& out, Diagnostics& diagnostics) {
  out = ProductionMetadata{};
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    diagnostics.error(path, "cannot open metadata.xml");
    return false;
  }
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string xml = stripComments(ss.str());
  if (xml.find("<ModelMetadata") == std::string::npos) {
    diagnostics.error(path, "not a ContextCapture metadata.xml (no <ModelMetadata> element)");
    return false;
  }
  std::string srs;
  if (!tagText(xml, "SRS", srs) || srs.empty()) {
    diagnostics.error(path, "metadata.xml has no <SRS>");
    return false;
  }
  out.srs = srs;
  std::string origin;
  if (tagText(xml, "SRSOrigin", origin)) {
    double v[3] = {0, 0, 0};
    const std::size_t n = parseNumbers(origin, v, 3);
    if (n < 2) {
      diagnostics.error(path, "cannot parse <SRSOrigin> '" + origin + "' (expected x,y[,z])");
      return false;
    }
    for (int i = 0; i < 3; ++i) {
      if (!std::isfinite(v[i])) {
        diagnostics.error(path, "<SRSOrigin> '" + origin + "' is not finite");
        return false;
      }
      out.srsOrigin[std::size_t(i)] = v[i];
    }
    out.hasOrigin = true;
  }
  return true;
}

Georeference georeferenceFrom(const ProductionMetadata& metadata, const std::string& file,
                              Diagnostics& diagnostics) {
  Georeference g;
  g.srs = metadata.srs;
  g.source = "metadata.xml";
  g.srsOrigin = metadata.srsOrigin;
  const std::string srs = trim(metadata.srs);
  if (srs.empty()) {
    diagnostics.error(file, "no SRS given");
    return g;
  }
  const auto& o = metadata.srsOrigin;

  CtxPtr ctx(proj_context_create());
  if (!ctx) {
    diagnostics.error(file, "cannot create a PROJ context");
    return g;
  }
  proj_log_level(ctx.get(), PJ_LOG_NONE);

  // "ENU:lat,lon": the frame is ENU at that point; SRSOrigin is an offset in ENU metres.
  if (srs.size() > 4 && (srs.compare(0, 4, "ENU:") == 0 || srs.compare(0, 4, "enu:") == 0)) {
    double ll[2] = {0, 0};
    if (parseNumbers(srs.substr(4), ll, 2) != 2 || !(std::abs(ll[0]) <= 90) || !(std::abs(ll[1]) <= 180)) {
      diagnostics.error(file, "cannot parse SRS '" + srs + "' (expected ENU:latitude,longitude in degrees)");
      return g;
    }
    const auto enu = enuToEcef(ll[1], ll[0], 0);
    std::array<double, 16> shift{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, o[0], o[1], o[2], 1};
    g.ecefFromLocal = mul(enu, shift);
    g.longitudeDeg = ll[1];
    g.latitudeDeg = ll[0];
    g.height = 0;
    if (o[0] != 0 || o[1] != 0 || o[2] != 0) {
      // Locate the shifted origin on the ellipsoid (geocentric -> geographic).
      PjPtr conv(proj_create_crs_to_crs(ctx.get(), "EPSG:4978", "EPSG:4979", nullptr));
      PjPtr norm(conv ? proj_normalize_for_visualization(ctx.get(), conv.get()) : nullptr);
      if (!norm) {
        diagnostics.error(file, "PROJ cannot convert ECEF to WGS84: " + projError(ctx.get()));
        g.ecefFromLocal = Georeference{}.ecefFromLocal;
        return g;
      }
      PJ_COORD c = proj_coord(g.ecefFromLocal[12], g.ecefFromLocal[13], g.ecefFromLocal[14], 0);
      c = proj_trans(norm.get(), PJ_FWD, c);
      g.longitudeDeg = c.xyz.x;
      g.latitudeDeg = c.xyz.y;
      g.height = c.xyz.z;
    }
    g.valid = true;
    return g;
  }

  // Everything else goes to PROJ whole: "EPSG:n", "EPSG:n+m", WKT1/WKT2, PROJJSON, proj strings.
  PjPtr src;
  const bool looksWkt = srs.find('[') != std::string::npos;
  if (looksWkt) {
    PROJ_STRING_LIST warnings = nullptr, errors = nullptr;
    const char* const options[] = {"STRICT=NO", nullptr};
    src.reset(proj_create_from_wkt(ctx.get(), srs.c_str(), options, &warnings, &errors));
    std::string why;
    if (!src && errors)
      for (auto e = errors; *e; ++e) why += std::string(why.empty() ? "" : "; ") + *e;
    proj_string_list_destroy(warnings);
    proj_string_list_destroy(errors);
    if (!src) {
      diagnostics.error(file, "PROJ cannot parse the SRS WKT" + (why.empty() ? std::string() : ": " + why));
      return g;
    }
  } else {
    src.reset(proj_create(ctx.get(), srs.c_str()));
    if (!src) {
      diagnostics.error(file, "unknown or unsupported SRS '" + srs + "': " + projError(ctx.get()));
      return g;
    }
  }
  if (!proj_is_crs(src.get())) {
    diagnostics.error(file, "SRS '" + srs.substr(0, 80) + "' is not a coordinate reference system");
    return g;
  }
  PjPtr dst(proj_create(ctx.get(), "EPSG:4979"));
  PjPtr op(dst ? proj_create_crs_to_crs_from_pj(ctx.get(), src.get(), dst.get(), nullptr, nullptr) : nullptr);
  PjPtr norm(op ? proj_normalize_for_visualization(ctx.get(), op.get()) : nullptr);
  if (!norm) {
    diagnostics.error(file, "PROJ finds no transformation from SRS '" + srs.substr(0, 80) +
                                "' to WGS84: " + projError(ctx.get()));
    return g;
  }
  PJ_COORD c = proj_coord(o[0], o[1], o[2], 0);
  c = proj_trans(norm.get(), PJ_FWD, c);
  if (!std::isfinite(c.xyz.x) || !std::isfinite(c.xyz.y) || !std::isfinite(c.xyz.z) ||
      std::abs(c.xyz.y) > 90 || std::abs(c.xyz.x) > 360) {
    diagnostics.error(file, "SRSOrigin cannot be transformed to WGS84 with SRS '" + srs.substr(0, 80) +
                                "': " + projError(ctx.get()));
    return g;
  }
  if (!metadata.hasOrigin)
    diagnostics.warning(file, "no <SRSOrigin>: the dataset frame origin is the SRS origin (0,0,0)");
  g.longitudeDeg = c.xyz.x;
  g.latitudeDeg = c.xyz.y;
  g.height = c.xyz.z;
  g.ecefFromLocal = enuToEcef(g.longitudeDeg, g.latitudeDeg, g.height);
  g.valid = true;
  return g;
}

namespace {

/// The SRS text of a --srs / georef.srs value: a file's content when it names one.
bool srsText(const std::string& value, std::string& text, const std::string& where, Diagnostics& diagnostics) {
  std::error_code ec;
  const std::string v = trim(value);
  if (v.find('[') == std::string::npos && std::filesystem::is_regular_file(v, ec)) {
    std::ifstream in(v, std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    text = trim(ss.str());
    if (!in || text.empty()) {
      diagnostics.error(v, "cannot read the SRS file (--srs / georef.srs)");
      return false;
    }
    return true;
  }
  text = v;
  if (text.empty()) {
    diagnostics.error(where, "--srs / georef.srs is empty");
    return false;
  }
  return true;
}

}  // namespace

Georeference georeferenceFromOptions(const GeorefOptions& options, const ProductionMetadata* metadata,
                                     const std::array<double, 3>& srsOriginWithout, const std::string& where,
                                     Diagnostics& diagnostics) {
  Georeference g;
  std::string srs;
  if (!options.srs.empty() && !srsText(options.srs, srs, where, diagnostics)) return g;
  if (options.origin) {
    const auto& o = *options.origin;  // lat, lon, h
    if (!srs.empty()) {
      // Checked (an SRS that PROJ cannot use is an error) and recorded; the frame is ENU at the origin.
      ProductionMetadata md;
      md.srs = srs;
      md.hasOrigin = true;
      Diagnostics check;
      const Georeference at0 = georeferenceFrom(md, where, check);
      for (auto& it : check.items)
        if (it.severity == Severity::Error) diagnostics.error(where, "--srs / georef.srs: " + it.message);
      if (!at0.valid) return g;
    }
    g.srs = srs.empty() ? "ENU:" + std::to_string(o[0]) + "," + std::to_string(o[1]) : srs;
    g.latitudeDeg = o[0];
    g.longitudeDeg = o[1];
    g.height = o[2];
    g.srsOrigin = {0, 0, 0};
    g.ecefFromLocal = enuToEcef(g.longitudeDeg, g.latitudeDeg, g.height);
    g.source = "options";
    g.valid = true;
    return g;
  }
  if (srs.empty()) {
    diagnostics.error(where, "no georeference options given");
    return g;
  }
  ProductionMetadata md;
  if (metadata) md = *metadata;
  md.srs = srs;
  if (!metadata) {
    md.srsOrigin = srsOriginWithout;
    md.hasOrigin = true;
  }
  g = georeferenceFrom(md, where, diagnostics);
  g.source = metadata ? "metadata.xml+options" : "options";
  return g;
}

bool egm96Undulation(double latitudeDeg, double longitudeDeg, double& undulation, std::string& error,
                     std::string* gridUsed) {
  CtxPtr ctx(proj_context_create());
  if (!ctx) {
    error = "cannot create a PROJ context";
    return false;
  }
  proj_log_level(ctx.get(), PJ_LOG_NONE);
  proj_context_set_enable_network(ctx.get(), 0);
  std::vector<std::string> grids;
  std::error_code ec;
  if (std::filesystem::is_regular_file("/usr/share/proj/egm96_15.gtx", ec)) grids.push_back("/usr/share/proj/egm96_15.gtx");
  grids.push_back("egm96_15.gtx");
  grids.push_back("us_nga_egm96_15.tif");
  std::string why;
  for (const auto& grid : grids) {
    // vgridshift: z_out = z_in + multiplier * N; +multiplier=1 takes orthometric 0 to N.
    const std::string def = "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
                            "+step +proj=vgridshift +grids=" + grid + " +multiplier=1";
    PjPtr p(proj_create(ctx.get(), def.c_str()));
    if (!p) {
      why = projError(ctx.get());
      continue;
    }
    PJ_COORD c = proj_coord(longitudeDeg, latitudeDeg, 0, 0);
    c = proj_trans(p.get(), PJ_FWD, c);
    if (!std::isfinite(c.xyz.z) || c.xyz.z == HUGE_VAL || std::abs(c.xyz.z) > 200) {
      why = projError(ctx.get());
      continue;
    }
    undulation = c.xyz.z;
    if (gridUsed) *gridUsed = grid;
    return true;
  }
  error = "PROJ cannot use the EGM96 geoid grid (looked for /usr/share/proj/egm96_15.gtx of Debian's proj-data, "
          "egm96_15.gtx and us_nga_egm96_15.tif on PROJ's search path): " + why;
  return false;
}

bool applyHeightOptions(Georeference& g, const GeorefOptions& options, const std::string& where,
                        Diagnostics& diagnostics) {
  if (options.vertical != "ellipsoidal" && options.vertical != "egm96") {
    diagnostics.error(where, "georef.vertical '" + options.vertical + "' is not one of ellipsoidal, egm96");
    return false;
  }
  if (!std::isfinite(options.heightOffset)) {
    diagnostics.error(where, "georef.height_offset is not finite");
    return false;
  }
  if (!g.valid) {
    if (options.vertical != "ellipsoidal" || options.heightOffset != 0) {
      diagnostics.error(where, "georef.vertical / georef.height_offset need a georeferenced input; this one has "
                               "none: give --srs <EPSG:n|WKT file> and/or --origin LAT,LON,H (georef.srs / "
                               "georef.origin)");
      return false;
    }
    return true;
  }
  double n = 0;
  if (options.vertical == "egm96") {
    std::string error, grid;
    if (!egm96Undulation(g.latitudeDeg, g.longitudeDeg, n, error, &grid)) {
      diagnostics.error(where, "georef.vertical egm96: " + error);
      return false;
    }
    diagnostics.info(where, "heights are orthometric (EGM96): geoid undulation " + std::to_string(n) +
                                " m at the origin added (grid " + grid + ")");
  }
  const double dh = n + options.heightOffset;
  g.verticalDatum = options.vertical;
  g.geoidUndulation = n;
  g.heightOffset = options.heightOffset;
  g.height += dh;
  // Along the frame's up axis (column 2) at the origin: for a frame that is ENU at the origin
  // this is enuToEcef(lon, lat, height + dh) exactly.
  for (int i = 0; i < 3; ++i) g.ecefFromLocal[std::size_t(12 + i)] += dh * g.ecefFromLocal[std::size_t(8 + i)];
  return true;
}

}  // namespace citylod
