// The perturbation model and the OBJ tile writer of `citylod perturb` (see perturb.h).
#include "tools/perturb/perturb.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <random>

#include "stages/ingest/ingest.h"

namespace fs = std::filesystem;

namespace citylod::perturb {

nlohmann::json TilePerturbation::toJson() const { return {{"gain", gain}, {"gamma", gamma}, {"whiteBalance", wb}}; }

TilePerturbation perturbationFor(const std::string& tileName, const PerturbOptions& o) {
  std::uint64_t h = 1469598103934665603ull ^ o.seed;
  for (unsigned char c : tileName) h = (h ^ c) * 1099511628211ull;
  std::mt19937_64 rng(h);
  // Uniform doubles from raw 64-bit draws (std::uniform_real_distribution is not portable).
  auto uni = [&](double lo, double hi) { return lo + (hi - lo) * double(rng() >> 11) * 0x1.0p-53; };
  TilePerturbation p;
  p.gain = uni(o.gainMin, o.gainMax);
  p.gamma = uni(o.gammaMin, o.gammaMax);
  p.wb = {1 + uni(-o.whiteBalance, o.whiteBalance), 1, 1 + uni(-o.whiteBalance, o.whiteBalance)};
  return p;
}

bool perturbTexture(Texture& t, const TilePerturbation& p, int jpegQuality) {
  cv::Mat img;
  try {
    img = cv::imdecode(cv::Mat(1, int(t.bytes.size()), CV_8U, t.bytes.data()), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception&) {
    return false;
  }
  if (img.empty() || img.depth() != CV_8U) return false;
  const int ch = img.channels();
  // LUT per channel (OpenCV order B, G, R).
  std::array<std::array<std::uint8_t, 256>, 4> lut{};
  for (int c = 0; c < 4; ++c) {
    const double wb = ch == 1 ? (p.wb[0] + p.wb[1] + p.wb[2]) / 3 : c < 3 ? p.wb[std::size_t(2 - c)] : 1.0;
    for (int v = 0; v < 256; ++v) {
      const double x = c == 3 ? v / 255.0 : std::clamp(p.gain * wb * std::pow(v / 255.0, p.gamma), 0.0, 1.0);
      lut[std::size_t(c)][std::size_t(v)] = std::uint8_t(std::lround(x * 255));
    }
  }
  for (int y = 0; y < img.rows; ++y) {
    std::uint8_t* row = img.ptr<std::uint8_t>(y);
    for (int x = 0; x < img.cols * ch; ++x) row[x] = lut[std::size_t(x % ch)][row[x]];
  }
  std::vector<std::uint8_t> out;
  const bool png = t.format == ImageFormat::Png;
  if (!(png ? cv::imencode(".png", img, out) : cv::imencode(".jpg", img, out, {cv::IMWRITE_JPEG_QUALITY, jpegQuality})))
    return false;
  t.bytes = std::move(out);
  t.format = png ? ImageFormat::Png : ImageFormat::Jpeg;
  return true;
}

bool writeObjTile(const Mesh& m, const std::string& dirPath, const std::string& name, Diagnostics& diag) {
  const fs::path dir(dirPath);
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) {
    diag.error(dir.string(), "cannot create folder: " + ec.message());
    return false;
  }
  std::string mtl;
  for (std::size_t i = 0; i < m.textures.size(); ++i) {
    const std::string file = name + "_" + std::to_string(i) + (m.textures[i].format == ImageFormat::Png ? ".png" : ".jpg");
    std::ofstream f(dir / file, std::ios::binary | std::ios::trunc);
    f.write(reinterpret_cast<const char*>(m.textures[i].bytes.data()), std::streamsize(m.textures[i].bytes.size()));
    if (!f) {
      diag.error((dir / file).string(), "cannot write");
      return false;
    }
    mtl += "newmtl m" + std::to_string(i) + "\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd " + file + "\n";
  }
  mtl += "newmtl untextured\nKd 0.5 0.5 0.5\nillum 1\n";
  std::ofstream fm(dir / (name + ".mtl"), std::ios::trunc);
  fm << mtl;
  std::ofstream fo(dir / (name + ".obj"), std::ios::trunc);
  fo << "# citylod perturb\nmtllib " << name << ".mtl\n";
  char buf[128];
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    std::snprintf(buf, sizeof buf, "v %.17g %.17g %.17g\n", m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]);
    fo << buf;
  }
  const bool uv = m.hasUvs();
  if (uv)
    for (std::size_t v = 0; v < m.vertexCount(); ++v) {
      // OBJ's v runs upwards; the reader flips it back (1 - (1 - v) may differ from v in the last bit).
      std::snprintf(buf, sizeof buf, "vt %.9g %.9g\n", double(m.uvs[2 * v]), double(1.0f - m.uvs[2 * v + 1]));
      fo << buf;
    }
  std::uint32_t current = 0xfffffffeu;
  for (std::size_t t = 0; t < m.triangleCount(); ++t) {
    const std::uint32_t tex = m.faceTexture.size() == m.triangleCount() ? m.faceTexture[t] : (m.textures.size() == 1 ? 0u : kNoTexture);
    if (tex != current) {
      fo << (tex == kNoTexture || tex >= m.textures.size() ? std::string("usemtl untextured\n") : "usemtl m" + std::to_string(tex) + "\n");
      current = tex;
    }
    fo << "f";
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t i = m.indices[3 * t + std::size_t(k)] + 1;
      fo << ' ' << i;
      if (uv) fo << '/' << i;
    }
    fo << '\n';
  }
  if (!fo || !fm) {
    diag.error((dir / (name + ".obj")).string(), "cannot write");
    return false;
  }
  return true;
}

nlohmann::json writePerturbedCopy(const std::string& input, const std::string& outDir, const PerturbOptions& o,
                                  Diagnostics& diag) {
  nlohmann::json manifest = {{"input", input},
                             {"seed", o.seed},
                             {"gain", {o.gainMin, o.gainMax}},
                             {"gamma", {o.gammaMin, o.gammaMax}},
                             {"whiteBalance", o.whiteBalance},
                             {"model", "v' = clamp(gain * wb[c] * v^gamma), v in [0,1] per sRGB channel"},
                             {"tiles", nlohmann::json::object()}};
  IngestOptions io;
  const IngestPlan plan = planInput(input, io);
  diag.merge(plan.diagnostics);
  if (plan.diagnostics.hasErrors()) return manifest;
  std::error_code ec;
  fs::create_directories(fs::path(outDir) / "Data", ec);
  for (const fs::path& meta : {fs::path(plan.root) / "metadata.xml", fs::path(input) / "metadata.xml"})
    if (fs::is_regular_file(meta, ec)) {
      fs::copy_file(meta, fs::path(outDir) / "metadata.xml", fs::copy_options::overwrite_existing, ec);
      if (ec) diag.error(meta.string(), "cannot copy: " + ec.message());
      break;
    }
  for (const SourceRecord& src : plan.sources) {
    IngestResult r = readTile(src, plan, io);
    diag.merge(r.diagnostics);
    if (r.diagnostics.hasErrors()) continue;
    const TilePerturbation p = perturbationFor(src.name, o);
    for (std::size_t i = 0; i < r.mesh.textures.size(); ++i)
      if (!perturbTexture(r.mesh.textures[i], p, o.jpegQuality))
        diag.warning(src.name, "texture " + std::to_string(i) + " cannot be decoded: copied unperturbed");
    writeObjTile(r.mesh, (fs::path(outDir) / "Data" / src.name).string(), src.name, diag);
    manifest["tiles"][src.name] = p.toJson();
  }
  std::ofstream(fs::path(outDir) / "perturbation.json") << manifest.dump(2) << "\n";
  return manifest;
}

}  // namespace citylod::perturb
