// pack_prep_check [CHARTS] [N]: the GPU chart preparation (pack_cuda.cu prepKernel, run here on the
// host emulation of CUDA, tests/pack/cuda_emu) against the CPU's prepare() (pack.cpp), chart by
// chart, field by field: counts, kept rotations, each template's size, key run, row runs, each
// row's longest run, solid square and probes, and the commit mask's bits. Several option sets.
// Needs no GPU (correctness only; the emulation is slow: N charts, default all).
#include "stages/pack/pack_cuda.cu"
#include "stages/pack/pack.cpp"
#include "bench/pack/chart_file.h"

using namespace citylod::pack;

int main(int argc, char** argv) {
  const std::string path = argc > 1 ? argv[1] : CITYLOD_PACK_DEFAULT_CHARTS;
  std::vector<Chart> all;
  std::string err;
  if (!bench::readAllCharts(path, all, err)) {
    std::fprintf(stderr, "%s\n", err.c_str());
    return 1;
  }
  if (argc > 2 && std::size_t(std::atoi(argv[2])) < all.size()) all.resize(std::size_t(std::atoi(argv[2])));
  all.push_back(Chart{});                                         // empty
  all.push_back(Chart{{{{5.5f, 5.5f, 5.5f, 5.5f, 5.5f, 5.5f}}}});  // degenerate: no texel overlapped
  all.push_back(Chart{{{{0, 0, 3000, 10, 20, 4500}}}});           // scaled down
  setenv("EMU_THREADS", "32", 1);
  int rc = 0;
  for (int variant = 0; variant < 4; ++variant) {
    PackOptions o;
    if (variant == 1) o.sharedGutter = true;
    if (variant == 2) o.gutter = 0, o.rotations = 1;
    if (variant == 3) o.gutter = 3, o.rotations = 2, o.maxPageSize = 1024;
    std::vector<std::shared_ptr<const Base>> bases;
    const std::vector<const std::vector<Chart>*> sets{&all};
    const std::string e = prepareBasesGpu(sets, o, bases);
    if (!e.empty()) {
      std::printf("variant %d: %s\n", variant, e.c_str());
      return 1;
    }
    const Base& b = *bases[0];
    const auto* P = static_cast<const detail::DevPrep*>(b.dev.get());
    std::size_t bad = 0, templates = 0;
    for (std::size_t i = 0; i < all.size(); ++i) {
      bool s = false;
      const Prepared cp = prepare(all[i], o, s);
      const Prepared& gp = b.prep[i];
      std::string why;
      if (cp.empty != gp.empty || s != bool(b.scaled[i])) why = "empty/scaled";
      else if (!cp.empty && (cp.texels != gp.texels || cp.grossTexels != gp.grossTexels || cp.ownTexels != gp.ownTexels))
        why = "counts " + std::to_string(cp.texels) + "/" + std::to_string(gp.texels) + " " + std::to_string(cp.grossTexels) +
              "/" + std::to_string(gp.grossTexels) + " " + std::to_string(cp.ownTexels) + "/" + std::to_string(gp.ownTexels);
      else if (cp.rotation != gp.rotation) why = "kept rotations";
      for (std::size_t t = 0; why.empty() && t < cp.test.size(); ++t) {
        ++templates;
        const Mask& m = cp.test[t];
        const detail::DevTmpl& d = P->tmpl[4 * i + t];
        if (d.w != m.w || d.h != m.h || d.words != m.words) why = "size";
        else if (d.keyRow != m.keyRow || d.keyOff != m.keyOff || d.keyLen != m.keyLen) why = "key run";
        else if (std::size_t(d.nruns) != m.runs.size() || !std::equal(m.runs.begin(), m.runs.end(), P->runs + d.runOff))
          why = "runs";
        else {
          std::vector<int> rl(std::size_t(m.h), 0);
          for (const std::uint64_t R : m.runs) rl[R & 0xFFFF] = std::max(rl[R & 0xFFFF], int(R >> 32));
          if (!std::equal(rl.begin(), rl.end(), P->rowLen + d.rowLenOff)) why = "row lengths";
          int lvl = -1;
          if (m.sq) for (lvl = 0; (4 << lvl) < m.sq; ++lvl) {}
          if (d.sqLvl != lvl || (m.sq && (d.sqX != m.sqX || d.sqY != m.sqY || d.nprobes != int(m.probes.size()))))
            why = "square";
          for (std::size_t q = 0; why.empty() && m.sq && q < m.probes.size(); ++q)
            if (d.probe[q] != (m.probes[q].level | m.probes[q].x << 2 | m.probes[q].y << 17)) why = "probe";
          const auto& cb = cp.commit[t].bits;
          if (why.empty() && !std::equal(cb.begin(), cb.end(), P->bits + d.commitOff)) why = "commit bits";
        }
      }
      if (!why.empty()) {
        if (bad < 5) std::printf("  variant %d chart %zu (%zu triangles): %s differs\n", variant, i, all[i].triangles.size(), why.c_str());
        ++bad;
      }
    }
    std::printf("variant %d (gutter %d%s, rotations %d): %zu charts, %zu templates, %s (%zu differ)\n", variant, o.gutter,
                o.sharedGutter ? " shared" : "", o.rotations, all.size(), templates, bad ? "DIFFER" : "EQUAL", bad);
    rc |= bad ? 1 : 0;
  }
  return rc;
}
