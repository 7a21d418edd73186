// Hybrid atlas packer: bitmap ("pixel") placement of rotated chart templates on page occupancy
// bitmaps, with rectangle templates for box-like charts.
//
// Method (after the packing of xatlas' PackCharts and of Lévy et al. 2002, "Least squares
// conformal maps", section 6, in its bitmap form):
//  1. Each chart is rasterized conservatively (a texel is the chart's when one of its triangles
//     overlaps the texel's open square) in its own frame: origin = floor(bounding-box minimum),
//     so whole-texel offsets keep the source texel grid. The bitmap is dilated by the gutter
//     (square structuring element): that footprint is the chart's own, no two footprints share
//     a texel, so two charts are at least 2*gutter texels apart. With sharedGutter the dilated
//     bitmap is only tested against the chart texels already placed (gutter texels apart).
//  2. Templates: rotations 0..R-1 quarter turns of the dilated bitmap (commit masks). Charts
//     whose raster fills >= rectFill of their box are tested as their full box (rectangle
//     packing on the same bitmap: fewer slivers left between boxes, and the 180-degree
//     templates drop out as duplicates); the committed bits are the exact shape either way,
//     so small charts still fill the holes. Templates whose test mask equals an earlier
//     one's are dropped (they could only lose the tie-break).
//  3. Charts go largest box first. For each chart, pages are tried in the order they were
//     opened; on the first page where any template fits, the candidate (template t, x, y) with
//     the smallest key (y + height_t, x, t) wins: lowest bottom edge, then leftmost, then the
//     lowest rotation ("bottom-left" on the bottom edge, which keeps the filled band low and
//     lets short charts drop into holes high up). A chart that fits no open page opens one.
//  4. Overlap tests are bitwise ANDs of packed 64-bit rows. The CPU search (searchPage) takes
//     the chart's templates' rows in increasing bottom edge, all templates at each bottom edge
//     (so no template scans past the winner's bottom), skips rows whose longest free run is
//     shorter than the template's longest run, and tries only the x where the template's solid
//     squares (side 4..32: the largest and the probes) land on free squares of the page (maps
//     kept per side): first per row the maps' row word masks of every square (which 64-column
//     words can hold a candidate), then per candidate word the maps' bits (64 columns per word
//     op), then the exact test; the first fit in the row is that template's best there. Every
//     filter is a necessary condition, so exact. The CUDA path (pack_cuda.cu) runs the
//     whole loop in one persistent kernel: all candidates in increasing bottom row, exact tests,
//     atomicMin on the key (same minimum), commit on the device, next chart.
//  5. A new page's width is sized to the remaining work (sqrt of the remaining footprint area
//     at 80% fill, at least the widest chart's narrow side; width trial t scales the sqrt term,
//     see trialFactor), its height may grow to maxPageSize; finished pages are cropped to
//     their content, rounded up to pageMultiple. With widthTrials > 1 the trial with the least
//     page area wins (then fewer pages, then the earlier trial).
#include "stages/pack/pack.h"

#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <cstdio>
#include <memory>
#include <numeric>
#include <thread>

#include "stages/pack/pack_internal.h"

namespace citylod::pack {
namespace {

using detail::Mask;
using detail::PageGrid;

constexpr double kRectFill = 0.90;   // raster fill of the box from which a chart packs as a rectangle
constexpr double kPageFill = 0.80;   // fill assumed when sizing a new page's width

struct Frame {
  double ox = 0, oy = 0;  // origin (floored bounding-box minimum), chart units
  float scale = 1;
  int w = 1, h = 1;       // raster size, texels
};

Frame chartFrame(const Chart& chart, float scale) {
  Frame f;
  f.scale = scale;
  if (chart.triangles.empty()) return f;
  double minx = chart.triangles[0][0], miny = chart.triangles[0][1], maxx = minx, maxy = miny;
  for (const auto& t : chart.triangles)
    for (int i = 0; i < 3; ++i) {
      minx = std::min(minx, double(t[2 * i]));
      maxx = std::max(maxx, double(t[2 * i]));
      miny = std::min(miny, double(t[2 * i + 1]));
      maxy = std::max(maxy, double(t[2 * i + 1]));
    }
  f.ox = std::floor(minx);
  f.oy = std::floor(miny);
  f.w = std::max(1, int(std::ceil(float((maxx - f.ox) * double(scale)))));
  f.h = std::max(1, int(std::ceil(float((maxy - f.oy) * double(scale)))));
  return f;
}

// Triangle vs. open texel square [i,i+1]x[j,j+1] by separating axes (box axes + edge normals).
bool triOverlapsTexel(const double* p, int i, int j) {
  constexpr double e = 1e-6;  // touching only is not overlapping
  const double cx = i + 0.5, cy = j + 0.5, hb = 0.5 - e;
  double mnx = std::min({p[0], p[2], p[4]}), mxx = std::max({p[0], p[2], p[4]});
  double mny = std::min({p[1], p[3], p[5]}), mxy = std::max({p[1], p[3], p[5]});
  if (mxx < cx - hb || mnx > cx + hb || mxy < cy - hb || mny > cy + hb) return false;
  for (int k = 0; k < 3; ++k) {
    const double ax = p[2 * k], ay = p[2 * k + 1];
    const double bx = p[2 * ((k + 1) % 3)], by = p[2 * ((k + 1) % 3) + 1];
    const double nx = by - ay, ny = ax - bx;
    if (nx == 0 && ny == 0) continue;
    double lo = 1e300, hi = -1e300;
    for (int m = 0; m < 3; ++m) {
      const double d = nx * p[2 * m] + ny * p[2 * m + 1];
      lo = std::min(lo, d);
      hi = std::max(hi, d);
    }
    const double c = nx * cx + ny * cy, r = (std::abs(nx) + std::abs(ny)) * hb;
    if (hi < c - r || lo > c + r) return false;
  }
  return true;
}

// Raster of the chart in its frame, w*h bytes, row-major.
std::vector<std::uint8_t> rasterize(const Chart& chart, const Frame& f) {
  std::vector<std::uint8_t> img(std::size_t(f.w) * f.h, 0);
  for (const auto& t : chart.triangles) {
    double p[6];
    for (int k = 0; k < 3; ++k) {
      p[2 * k] = (double(t[2 * k]) - f.ox) * double(f.scale);
      p[2 * k + 1] = (double(t[2 * k + 1]) - f.oy) * double(f.scale);
    }
    const int x0 = std::clamp(int(std::floor(std::min({p[0], p[2], p[4]}))), 0, f.w - 1);
    const int x1 = std::clamp(int(std::floor(std::max({p[0], p[2], p[4]}))), 0, f.w - 1);
    const int y0 = std::clamp(int(std::floor(std::min({p[1], p[3], p[5]}))), 0, f.h - 1);
    const int y1 = std::clamp(int(std::floor(std::max({p[1], p[3], p[5]}))), 0, f.h - 1);
    for (int j = y0; j <= y1; ++j)
      for (int i = x0; i <= x1; ++i)
        if (triOverlapsTexel(p, i, j)) img[std::size_t(j) * f.w + i] = 1;
  }
  if (!chart.triangles.empty() && std::find(img.begin(), img.end(), 1) == img.end()) {
    // Degenerate chart (zero area on texel boundaries): it still owns the texel of its first vertex.
    const auto& t = chart.triangles[0];
    const int i = std::clamp(int((double(t[0]) - f.ox) * double(f.scale)), 0, f.w - 1);
    const int j = std::clamp(int((double(t[1]) - f.oy) * double(f.scale)), 0, f.h - 1);
    img[std::size_t(j) * f.w + i] = 1;
  }
  return img;
}

std::vector<std::uint8_t> dilate(const std::vector<std::uint8_t>& img, int w, int h, int g) {
  const int W = w + 2 * g, H = h + 2 * g;
  std::vector<std::uint8_t> row(std::size_t(W) * h, 0), out(std::size_t(W) * H, 0);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      if (img[std::size_t(y) * w + x])
        for (int k = 0; k <= 2 * g; ++k) row[std::size_t(y) * W + x + k] = 1;
  for (int y = 0; y < h; ++y)
    for (int k = 0; k <= 2 * g; ++k) {
      std::uint8_t* o = &out[std::size_t(y + k) * W];
      const std::uint8_t* s = &row[std::size_t(y) * W];
      for (int x = 0; x < W; ++x) o[x] |= s[x];
    }
  return out;
}

// Rotates a w*h byte image by r quarter turns (same rule as mapPoint).
std::vector<std::uint8_t> rotate(const std::vector<std::uint8_t>& img, int w, int h, int r, int& ow, int& oh) {
  ow = (r & 1) ? h : w;
  oh = (r & 1) ? w : h;
  std::vector<std::uint8_t> out(img.size());
  for (int j = 0; j < h; ++j)
    for (int i = 0; i < w; ++i) {
      int x = i, y = j;
      if (r == 1) x = j, y = w - 1 - i;
      else if (r == 2) x = w - 1 - i, y = h - 1 - j;
      else if (r == 3) x = h - 1 - j, y = i;
      out[std::size_t(y) * ow + x] = img[std::size_t(j) * w + i];
    }
  return out;
}

Mask toMask(const std::vector<std::uint8_t>& img, int w, int h) {
  Mask m;
  m.w = w;
  m.h = h;
  m.words = (w + 63) / 64;
  m.bits.assign(std::size_t(m.words) * h, 0);
  for (int y = 0; y < h; ++y) {
    int run = 0;
    for (int x = 0; x < w; ++x) {
      if (img[std::size_t(y) * w + x]) {
        m.bits[std::size_t(y) * m.words + x / 64] |= std::uint64_t(1) << (x % 64);
        ++run;
        if (run > m.keyLen) m.keyLen = run, m.keyRow = y, m.keyOff = x - run + 1;
      } else {
        run = 0;
      }
    }
  }
  return m;
}

bool sameMask(const Mask& a, const Mask& b) { return a.w == b.w && a.h == b.h && a.bits == b.bits; }

struct Prepared {
  Frame frame;
  std::size_t texels = 0;         // raw raster texels
  std::size_t grossTexels = 0;    // dilated
  std::size_t ownTexels = 0;      // the least footprint a chart can have: dilated by the part of the gutter it owns
  std::vector<Mask> test;         // per kept template
  std::vector<Mask> commit;
  std::vector<int> rotation;      // rotation of each kept template
  bool empty = true;
};

void findSquare(Mask& m);

// Mask::runs of a test mask (key row first).
void maskRuns(Mask& m) {
  m.runs.clear();
  auto rowRuns = [&](int r) {
    const std::uint64_t* row = &m.bits[std::size_t(r) * m.words];
    for (int c = 0; c < m.w;) {
      if (!((row[c >> 6] >> (c & 63)) & 1u)) {
        ++c;
        continue;
      }
      const int a = c;
      while (c < m.w && ((row[c >> 6] >> (c & 63)) & 1u)) ++c;
      m.runs.push_back(std::uint64_t(r) | (std::uint64_t(a) << 16) | (std::uint64_t(c - a) << 32));
    }
  };
  rowRuns(m.keyRow);
  for (int r = 0; r < m.h; ++r)
    if (r != m.keyRow) rowRuns(r);
}

// The chart's frame, scaled down (scaled = true) when its raster and gutter exceed a page.
Frame prepFrame(const Chart& chart, const PackOptions& o, bool& scaled) {
  float scale = 1;
  Frame f = chartFrame(chart, scale);
  const int limit = o.maxPageSize - 2 * o.gutter;
  if (f.w > limit || f.h > limit) {
    scaled = true;
    scale = float(double(limit) / double(std::max(f.w, f.h)));
    do {
      f = chartFrame(chart, scale);
      scale *= 0.999f;
    } while (f.w > limit || f.h > limit);
  }
  return f;
}

Prepared prepare(const Chart& chart, const PackOptions& o, bool& scaled) {
  Prepared p;
  scaled = false;
  if (chart.triangles.empty()) return p;
  p.empty = false;
  p.frame = prepFrame(chart, o, scaled);
  const auto raw = rasterize(chart, p.frame);
  p.texels = std::size_t(std::count(raw.begin(), raw.end(), std::uint8_t(1)));
  const auto dil = dilate(raw, p.frame.w, p.frame.h, o.gutter);
  p.grossTexels = std::size_t(std::count(dil.begin(), dil.end(), std::uint8_t(1)));
  if (!o.sharedGutter || o.gutter < 2) {
    p.ownTexels = o.sharedGutter ? p.texels : p.grossTexels;
  } else {
    // Shared gutter g: texels of two charts are > g apart, so their dilations by g/2 are disjoint.
    const auto half = dilate(raw, p.frame.w, p.frame.h, o.gutter / 2);
    p.ownTexels = std::size_t(std::count(half.begin(), half.end(), std::uint8_t(1)));
  }
  const int W = p.frame.w + 2 * o.gutter, H = p.frame.h + 2 * o.gutter;
  const bool rect = double(p.texels) >= kRectFill * double(p.frame.w) * double(p.frame.h);
  const int nrot = o.rotations >= 4 ? 4 : (o.rotations >= 2 ? 2 : 1);
  for (int r = 0; r < nrot; ++r) {
    int ow = 0, oh = 0;
    const auto img = rotate(dil, W, H, r, ow, oh);
    Mask test = rect ? toMask(std::vector<std::uint8_t>(img.size(), 1), ow, oh) : toMask(img, ow, oh);
    bool dup = false;
    for (const auto& t : p.test) dup = dup || sameMask(t, test);
    if (dup) continue;
    findSquare(test);
    maskRuns(test);
    p.test.push_back(std::move(test));
    if (o.sharedGutter) {
      // Commit the chart's own texels only: the next chart's dilated test keeps it `gutter` away.
      std::vector<std::uint8_t> padded(std::size_t(W) * H, 0);
      for (int y = 0; y < p.frame.h; ++y)
        for (int x = 0; x < p.frame.w; ++x)
          padded[std::size_t(y + o.gutter) * W + x + o.gutter] = raw[std::size_t(y) * p.frame.w + x];
      int rw = 0, rh = 0;
      const auto turned = rotate(padded, W, H, r, rw, rh);
      p.commit.push_back(toMask(turned, rw, rh));
    } else {
      p.commit.push_back(toMask(img, ow, oh));
    }
    p.rotation.push_back(r);
  }
  return p;
}

int roundUp(int v, int m) { return m > 1 ? (v + m - 1) / m * m : v; }

int rowMaxRun(const std::uint64_t* row, int stride) {
  int best = 0, run = 0;
  for (int k = 0; k < stride; ++k) {
    const std::uint64_t w = row[k];
    if (w == 0) {
      run += 64;
      continue;
    }
    if (w == ~std::uint64_t(0)) {
      best = std::max(best, run);
      run = 0;
      continue;
    }
    int bit = 0;
    while (bit < 64) {
      const std::uint64_t rest = w >> bit;
      if ((rest & 1) == 0) {  // free bits up to the next set one
        const int z = rest == 0 ? 64 - bit : std::countr_zero(rest);
        run += z;
        bit += z;
      } else {
        best = std::max(best, run);
        run = 0;
        const int o = std::countr_one(rest);
        bit += o;
      }
    }
  }
  return std::max(best, run);
}

void updateSquares(PageGrid& g, int y0, int y1, int x0, int x1);

PageGrid newPage(int wlimit, int hlimit) {
  PageGrid g;
  g.wlimit = wlimit;
  g.hlimit = hlimit;
  g.stride = (wlimit + 63) / 64;
  g.occ.assign(std::size_t(g.stride) * hlimit, 0);
  if (wlimit % 64)
    for (int y = 0; y < hlimit; ++y) g.occ[std::size_t(y) * g.stride + g.stride - 1] = ~std::uint64_t(0) << (wlimit % 64);
  g.maxRun.assign(std::size_t(hlimit), wlimit);
  for (int l = 0; l < 4; ++l) {
    g.freeSq[l].assign(g.occ.size() + 1, 0);  // + 1: the search reads a row's word stride (RowScan::bits64)
    g.rowSq[l].assign(g.occ.size(), 0);
    g.sqWords[l].assign(std::size_t(hlimit) * std::size_t((g.stride + 63) / 64), 0);
  }
  updateSquares(g, 0, hlimit, 0, wlimit);
  return g;
}

// Horizontal erosion of one word of a packed row: bit i = AND of row bits i..i+side-1
// (side a power of 2, <= 32, so the next word is all it needs).
inline std::uint64_t erodeWord(std::uint64_t lo, std::uint64_t hi, int side) {
  for (int k = 1; k < side; k *= 2) {
    lo &= (lo >> k) | (hi << (64 - k));
    hi &= hi >> k;
  }
  return lo;
}

void erodeRow(const std::uint64_t* in, std::uint64_t* out, int words, int side) {
  for (int w = 0; w < words; ++w) out[w] = erodeWord(in[w], w + 1 < words ? in[w + 1] : 0, side);
}

// Solid side x side squares of a packed bitmap: out bit (x, y) = all of [x, x+side) x [y, y+side).
std::vector<std::uint64_t> solidSquares(const std::vector<std::uint64_t>& bits, int words, int h, int side) {
  std::vector<std::uint64_t> rows(bits.size()), out(bits.size(), 0);
  for (int y = 0; y < h; ++y) erodeRow(&bits[std::size_t(y) * words], &rows[std::size_t(y) * words], words, side);
  for (int y = 0; y + side <= h; ++y)
    for (int w = 0; w < words; ++w) {
      std::uint64_t v = ~std::uint64_t(0);
      for (int d = 0; d < side; ++d) v &= rows[std::size_t(y + d) * words + w];
      out[std::size_t(y) * words + w] = v;
    }
  return out;
}

void findSquare(Mask& m) {
  m.probes.clear();
  bool first = true;
  for (int l = 3; l >= 0; --l) {
    const int side = 4 << l;
    if (m.w < side || m.h < side) continue;
    const auto sq = solidSquares(m.bits, m.words, m.h, side);
    // First, last, leftmost and rightmost solid squares of this side.
    int fx = -1, fy = -1, lx = -1, ly = -1, minx = 1 << 30, minxy = 0, maxx = -1, maxxy = 0;
    for (int y = 0; y < m.h; ++y)
      for (int w = 0; w < m.words; ++w)
        for (std::uint64_t v = sq[std::size_t(y) * m.words + w]; v; v &= v - 1) {
          const int x = 64 * w + std::countr_zero(v);
          if (fx < 0) fx = x, fy = y;
          lx = x, ly = y;
          if (x < minx) minx = x, minxy = y;
          if (x > maxx) maxx = x, maxxy = y;
        }
    if (fx < 0) continue;
    if (first) {
      m.sq = side, m.sqX = fx, m.sqY = fy;
      first = false;
    } else if (l != 0) {
      continue;  // besides the largest side, probe only with the smallest
    }
    m.probes.push_back({l, lx, ly});
    m.probes.push_back({l, minx, minxy});
    m.probes.push_back({l, maxx, maxxy});
  }
}

// Recomputes the page's free-square maps after rows [y0, y1), columns [x0, x1) changed.
void updateSquares(PageGrid& g, int y0, int y1, int x0, int x1) {
  const int w0 = std::max(0, (x0 - 32) / 64), w1 = std::min(g.stride - 1, x1 / 64);
  for (int l = 0; l < 4; ++l) {
    const int side = 4 << l;
    std::vector<std::uint64_t>& rs = g.rowSq[l];
    for (int y = y0; y < y1; ++y) {
      const std::uint64_t* o = &g.occ[std::size_t(y) * g.stride];
      for (int w = w0; w <= w1; ++w)
        rs[std::size_t(y) * g.stride + w] = erodeWord(~o[w], w + 1 < g.stride ? ~o[w + 1] : 0, side);
    }
    for (int y = std::max(0, y0 - side + 1); y < y1; ++y)
      for (int w = w0; w <= w1; ++w) {
        std::uint64_t v = 0;
        if (y + side <= g.hlimit) {
          v = ~std::uint64_t(0);
          for (int d = 0; d < side; ++d) v &= rs[std::size_t(y + d) * g.stride + w];
        }
        g.freeSq[l][std::size_t(y) * g.stride + w] = v;
      }
    for (int y = std::max(0, y0 - side + 1); y < y1; ++y) {
      const int aw = (g.stride + 63) / 64;
      std::uint64_t* words = &g.sqWords[l][std::size_t(y) * std::size_t(aw)];
      std::fill(words, words + aw, std::uint64_t(0));
      for (int w = 0; w < g.stride; ++w)
        if (g.freeSq[l][std::size_t(y) * g.stride + w]) words[w >> 6] |= std::uint64_t(1) << (w & 63);
    }
  }
}

// The placements x0 + i (bits of c) of `m` with its top row on page row y that are free on
// every run of the mask: exact, 64 placements at a time.
std::uint64_t exactWord(const PageGrid& g, const Mask& m, int x0, int y, std::uint64_t c) {
  const int stride = g.stride;
  for (const std::uint64_t run : m.runs) {
    const int r = int(run & 0xFFFFu), a = int((run >> 16) & 0xFFFFu), len = int(run >> 32);
    const std::uint64_t* row = &g.occ[std::size_t(y + r) * std::size_t(stride)];
    for (int c0 = 0; c0 < len && c; c0 += 64) {
      const int l = std::min(64, len - c0), p = x0 + a + c0, w0 = p >> 6, s = p & 63;
      const std::uint64_t f0 = w0 < stride ? ~row[w0] : 0, f1 = w0 + 1 < stride ? ~row[w0 + 1] : 0;
      std::uint64_t lo = f0, hi = f1;
      if (s) {
        const std::uint64_t f2 = w0 + 2 < stride ? ~row[w0 + 2] : 0;
        lo = (f0 >> s) | (f1 << (64 - s));
        hi = (f1 >> s) | (f2 << (64 - s));
      }
      c &= detail::erodeWindow(lo, hi, l);
    }
    if (!c) break;
  }
  return c;
}

// One template's search on one page, row by row: first(y) = the first x (x <= wlimit - w) where
// `m` fits with its top row on page row y, or -1. Exact: every filter is a necessary condition.
//  - the key row's longest run against the page row's longest free run (PageGrid::maxRun);
//  - with a solid square (Mask::sq): the square and the probes must land on free squares of the
//    page (the free-square maps, side 4..32). Per row, first the maps' row word masks (sqWords) of
//    every filter: a candidate word W (x in [64 W, 64 W + 63]) needs a set bit in word W + dx/64
//    or W + dx/64 + 1 of each filter's map row (as on the GPU path); then, per candidate word, the
//    maps' bits (64 placements at a time), then the exact test (exactWord).
class RowScan {
 public:
  RowScan(const PageGrid& g, const Mask& m) : g_(g), m_(m), xMax_(g.wlimit - m.w) {
    stride_ = g.stride;
    aw_ = (stride_ + 63) / 64;
    lastW_ = xMax_ >> 6;
    wordsMask_ = lastW_ < 63 ? (std::uint64_t(2) << std::max(0, lastW_)) - 1 : ~std::uint64_t(0);
    if (m.sq) {
      const int lvl = std::countr_zero(unsigned(m.sq)) - 2;
      auto add = [&](int l, int dx, int dy) {
        f_[nf_++] = {g.freeSq[l].data(), g.sqWords[l].data(), dx, dy, dx >> 6};
      };
      add(lvl, m.sqX, m.sqY);
      for (const Mask::Probe& p : m.probes)
        if (nf_ < kMaxFilters) add(p.level, p.x, p.y);
    }
  }
  /// False when the template is wider than the page (no x at all).
  bool fitsWidth() const { return xMax_ >= 0; }
  int first(int y) const {
    if (g_.maxRun[std::size_t(y + m_.keyRow)] < m_.keyLen) return -1;
    if (nf_ == 0) {
      for (int x0 = 0; x0 <= xMax_; x0 += 64) {
        std::uint64_t c = ~std::uint64_t(0);
        if (xMax_ - x0 < 63) c &= (std::uint64_t(1) << (xMax_ - x0 + 1)) - 1;
        if ((c = exactWord(g_, m_, x0, y, c))) return x0 + std::countr_zero(c);
      }
      return -1;
    }
    if (aw_ == 1) {
      // Pages up to 4096 texels wide: one word of row word mask per map row.
      std::uint64_t todo = wordsMask_;
      for (int k = 0; todo && k < nf_; ++k) {
        const std::uint64_t wa = f_[k].words[y + f_[k].dy];
        const int sw = f_[k].sw;
        todo &= (wa >> sw) | (sw + 1 < 64 ? wa >> (sw + 1) : 0);
      }
      for (; todo; todo &= todo - 1)
        if (const int x = tryWord(y, std::countr_zero(todo)); x >= 0) return x;
      return -1;
    }
    for (int W = 0; W <= lastW_; ++W) {
      bool cand = true;
      for (int k = 0; cand && k < nf_; ++k) cand = wordSet(f_[k], y, W + f_[k].sw) || wordSet(f_[k], y, W + f_[k].sw + 1);
      if (!cand) continue;
      if (const int x = tryWord(y, W); x >= 0) return x;
    }
    return -1;
  }

 private:
  static constexpr int kMaxFilters = 8;  // the square and at most 6 probes (findSquare)
  struct Filter {
    const std::uint64_t* map;    // freeSq[level], row 0
    const std::uint64_t* words;  // sqWords[level], row 0
    int dx, dy, sw;              // where the square lies in the mask; sw = dx / 64
  };
  // 64 bits of a free-square map row from column col on. col = x0 + dx <= xMax + w - 1 < wlimit,
  // so word i is in the row; word i + 1 may be the next row's first (or the map's padding word):
  // its bits land only at candidates x > xMax, which the first filter has cleared.
  std::uint64_t bits64(const std::uint64_t* map, int row, int col) const {
    const std::uint64_t* r = map + std::size_t(row) * std::size_t(stride_);
    const int i = col >> 6, sh = col & 63;
    return sh ? (r[i] >> sh) | (r[i + 1] << (64 - sh)) : r[i];
  }
  bool wordSet(const Filter& fl, int y, int w) const {
    const std::uint64_t* wa = fl.words + std::size_t(y + fl.dy) * std::size_t(aw_);
    return w < stride_ && ((wa[w >> 6] >> (w & 63)) & 1u);
  }
  // Candidate x0 = 64 W: every filter's bits at x0 + dx (64 of them) AND'ed, then exact.
  int tryWord(int y, int W) const {
    const int x0 = 64 * W;
    std::uint64_t c = bits64(f_[0].map, y + f_[0].dy, x0 + f_[0].dx);
    if (xMax_ - x0 < 63) c &= (std::uint64_t(1) << (xMax_ - x0 + 1)) - 1;
    // All filters' loads at once (independent, so their cache misses overlap), no early exit.
    for (int k = 1; k < nf_; ++k) c &= bits64(f_[k].map, y + f_[k].dy, x0 + f_[k].dx);
    if (c && (c = exactWord(g_, m_, x0, y, c))) return x0 + std::countr_zero(c);
    return -1;
  }
  const PageGrid& g_;
  const Mask& m_;
  int xMax_ = 0, stride_ = 0, aw_ = 1, lastW_ = 0;
  std::uint64_t wordsMask_ = 0;
  Filter f_[kMaxFilters];
  int nf_ = 0;
};

// First fit of `m` in raster order with y <= yMax; the key for template t, or kNoKey (one
// template alone: bench/pack/pack_profile; the placement loop uses searchPage).
[[maybe_unused]] std::uint64_t searchTemplate(const PageGrid& g, const Mask& m, int t, int yMax) {
  yMax = std::min(yMax, g.hlimit - m.h);
  const RowScan s(g, m);
  if (!s.fitsWidth()) return detail::kNoKey;
  for (int y = 0; y <= yMax; ++y)
    if (const int x = s.first(y); x >= 0) return detail::makeKey(y + m.h, x, int(t));
  return detail::kNoKey;
}

// The minimum key over all templates of a chart on one page, or kNoKey: the templates' rows in
// increasing bottom edge b = y + h, all templates at each b (their first x there), so no
// template scans past the winner's bottom edge. The same minimum as the least of
// searchTemplate over the templates.
std::uint64_t searchPage(const PageGrid& g, const std::vector<Mask>& tests) {
  const int nt = int(tests.size());
  std::vector<RowScan> scans;
  scans.reserve(std::size_t(nt));
  int bmin = g.hlimit + 1, bmax = 0;
  for (int t = 0; t < nt; ++t) {
    scans.emplace_back(g, tests[std::size_t(t)]);
    if (!scans.back().fitsWidth() || tests[std::size_t(t)].h > g.hlimit) continue;
    bmin = std::min(bmin, tests[std::size_t(t)].h);
    bmax = g.hlimit;
  }
  for (int b = bmin; b <= bmax; ++b) {
    std::uint64_t best = detail::kNoKey;
    for (int t = 0; t < nt; ++t) {
      const Mask& m = tests[std::size_t(t)];
      const int y = b - m.h;
      if (y < 0 || !scans[std::size_t(t)].fitsWidth()) continue;
      if (const int x = scans[std::size_t(t)].first(y); x >= 0) best = std::min(best, detail::makeKey(b, x, t));
    }
    if (best != detail::kNoKey) return best;
  }
  return detail::kNoKey;
}

void commit(PageGrid& g, const Mask& m, int x, int y) {
  for (int r = 0; r < m.h; ++r) {
    std::uint64_t* occ = &g.occ[std::size_t(y + r) * g.stride];
    for (int k = 0; k < m.words; ++k) {
      const std::uint64_t b = m.bits[std::size_t(r) * m.words + k];
      if (!b) continue;
      const int pos = x + 64 * k, wi = pos >> 6, s = pos & 63;
      occ[wi] |= b << s;
      if (s && (b >> (64 - s))) occ[wi + 1] |= b >> (64 - s);
    }
    g.maxRun[std::size_t(y + r)] = rowMaxRun(occ, g.stride);
  }
  g.usedW = std::max(g.usedW, x + m.w);
  g.usedH = std::max(g.usedH, y + m.h);
  updateSquares(g, y, y + m.h, x, x + m.w);
}

}  // namespace

std::array<float, 2> mapPoint(const Chart& chart, const Placement& placement, float x, float y) {
  const Frame f = chartFrame(chart, placement.scale);
  const double qx = (double(x) - f.ox) * double(f.scale), qy = (double(y) - f.oy) * double(f.scale);
  double rx = qx, ry = qy;
  switch (placement.rotation & 3) {
    case 1: rx = qy, ry = f.w - qx; break;
    case 2: rx = f.w - qx, ry = f.h - qy; break;
    case 3: rx = f.h - qy, ry = qx; break;
    default: break;
  }
  return {float(rx + placement.x), float(ry + placement.y)};
}

bool cudaAvailable() { return detail::cudaDevicePresent(); }

bool writeChartSet(const std::string& path, const std::vector<Chart>& charts) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) return false;
  bool ok = std::fwrite("CLCHART1", 1, 8, f) == 8;
  auto u32 = [&](std::uint32_t v) { ok = ok && std::fwrite(&v, 4, 1, f) == 1; };
  u32(1);
  u32(0);
  u32(0);
  u32(std::uint32_t(charts.size()));
  for (const auto& c : charts) {
    u32(std::uint32_t(c.triangles.size()));
    ok = ok && std::fwrite(c.triangles.data(), sizeof(float) * 6, c.triangles.size(), f) == c.triangles.size();
  }
  return std::fclose(f) == 0 && ok;
}

namespace {

// One chart set after preparation: charts' templates, the packing order and, per position k in
// that order, the width a page opened for chart k gets.
struct Base {  // what all width trials of one set share
  std::vector<Prepared> prep;
  std::vector<std::uint8_t> scaled;
  std::vector<std::size_t> order;
  /// Prepared on the GPU (cudaPrepare): the templates are on the device (this set's charts from
  /// chart devFirst on); prep holds the counts, rotations and template sizes only.
  std::shared_ptr<void> dev;
  std::size_t devFirst = 0;
};
struct Job {
  std::shared_ptr<const Base> base;
  std::vector<int> newPageW;
  std::size_t set = 0;
};

struct Placed {
  std::uint32_t page = 0;
  std::uint64_t key = detail::kNoKey;
};
using PageInfo = std::array<std::int32_t, 3>;  // wlimit, usedW, usedH

void orderCharts(Base& base);

std::shared_ptr<Base> prepareBase(const std::vector<Chart>& charts, const PackOptions& o, unsigned threads) {
  auto base = std::make_shared<Base>();
  // Prepare every chart (parallel over charts; each result depends on its chart only).
  base->prep.assign(charts.size(), Prepared{});
  base->scaled.assign(charts.size(), 0);
  {
    const unsigned n = std::max(1u, std::min<unsigned>(threads, unsigned(charts.size())));
    std::vector<std::thread> ts;
    std::atomic<std::size_t> next{0};
    auto work = [&] {
      for (std::size_t i; (i = next.fetch_add(1)) < charts.size();) {
        bool s = false;
        base->prep[i] = prepare(charts[i], o, s);
        base->scaled[i] = s;
      }
    };
    for (unsigned i = 1; i < n; ++i) ts.emplace_back(work);
    work();
    for (auto& t : ts) t.join();
  }
  orderCharts(*base);
  return base;
}

// The packing order: largest box first (then the longer side, then the input order).
void orderCharts(Base& base) {
  const auto& prep = base.prep;
  auto& order = base.order;
  for (std::size_t i = 0; i < prep.size(); ++i)
    if (!prep[i].empty) order.push_back(i);
  auto boxArea = [&](std::size_t i) { return std::int64_t(prep[i].commit[0].w) * prep[i].commit[0].h; };
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    const auto aa = boxArea(a), ab = boxArea(b);
    if (aa != ab) return aa > ab;
    const int ma = std::max(prep[a].commit[0].w, prep[a].commit[0].h), mb = std::max(prep[b].commit[0].w, prep[b].commit[0].h);
    if (ma != mb) return ma > mb;
    return a < b;
  });
}

#ifdef CITYLOD_PACK_CUDA
// The GPU path's preparation of every set at once: frames and the triangles in them on the host,
// the rest (raster, dilation, templates) on the device (cudaPrepare), the same as prepare().
std::string prepareBasesGpu(const std::vector<const std::vector<Chart>*>& sets, const PackOptions& o,
                            std::vector<std::shared_ptr<const Base>>& bases) {
  detail::GpuPrepIn in;
  in.gutter = o.gutter;
  in.shared = o.sharedGutter;
  in.nrot = o.rotations >= 4 ? 4 : (o.rotations >= 2 ? 2 : 1);
  in.tri.push_back(0);
  std::vector<std::shared_ptr<Base>> bs;
  std::size_t first = 0;
  for (const auto* set : sets) {
    auto b = std::make_shared<Base>();
    b->prep.assign(set->size(), Prepared{});
    b->scaled.assign(set->size(), 0);
    b->devFirst = first;
    first += set->size();
    for (std::size_t i = 0; i < set->size(); ++i) {
      const Chart& chart = (*set)[i];
      Prepared& p = b->prep[i];
      if (chart.triangles.empty()) {
        in.w.push_back(0), in.h.push_back(0), in.degX.push_back(0), in.degY.push_back(0);
        in.tri.push_back(in.tri.back());
        continue;
      }
      bool s = false;
      p.frame = prepFrame(chart, o, s);
      b->scaled[i] = s;
      const Frame& f = p.frame;
      in.w.push_back(f.w), in.h.push_back(f.h);
      for (const auto& t : chart.triangles) {  // as in rasterize()
        double q[6];
        for (int k = 0; k < 3; ++k) {
          q[2 * k] = (double(t[2 * k]) - f.ox) * double(f.scale);
          q[2 * k + 1] = (double(t[2 * k + 1]) - f.oy) * double(f.scale);
        }
        in.p.insert(in.p.end(), q, q + 6);
        in.box.push_back(std::clamp(int(std::floor(std::min({q[0], q[2], q[4]}))), 0, f.w - 1));
        in.box.push_back(std::clamp(int(std::floor(std::max({q[0], q[2], q[4]}))), 0, f.w - 1));
        in.box.push_back(std::clamp(int(std::floor(std::min({q[1], q[3], q[5]}))), 0, f.h - 1));
        in.box.push_back(std::clamp(int(std::floor(std::max({q[1], q[3], q[5]}))), 0, f.h - 1));
      }
      in.tri.push_back(in.tri.back() + std::int64_t(chart.triangles.size()));
      const auto& t = chart.triangles[0];
      in.degX.push_back(std::clamp(int((double(t[0]) - f.ox) * double(f.scale)), 0, f.w - 1));
      in.degY.push_back(std::clamp(int((double(t[1]) - f.oy) * double(f.scale)), 0, f.h - 1));
    }
    bs.push_back(b);
  }
  detail::GpuPrepOut out;
  const std::string e = detail::cudaPrepare(in, out);
  if (!e.empty()) return e;
  const int g = o.gutter;
  for (auto& b : bs) {
    b->dev = out.dev;
    for (std::size_t i = 0; i < b->prep.size(); ++i) {
      Prepared& p = b->prep[i];
      const std::size_t c = b->devFirst + i;
      if (in.w[c] == 0) continue;
      p.empty = false;
      p.texels = out.texels[c];
      p.grossTexels = out.gross[c];
      p.ownTexels = out.own[c];
      const int W = p.frame.w + 2 * g, H = p.frame.h + 2 * g;
      for (int t = 0; t < out.kept[5 * c]; ++t) {
        const int r = out.kept[5 * c + 1 + std::size_t(t)];
        Mask m;  // its size only (the masks are on the device)
        m.w = (r & 1) ? H : W;
        m.h = (r & 1) ? W : H;
        p.commit.push_back(m);
        p.rotation.push_back(r);
      }
    }
    orderCharts(*b);
    bases.push_back(b);
  }
  return {};
}
#endif

// Width trial `trial` scales the width of new pages: 1, 1 - d, 1 + d, 1 - 2d, ... (d = 6%).
double trialFactor(int trial) { return 1 + 0.06 * ((trial + 1) / 2) * (trial % 2 ? -1 : 1); }

// Per position k in the order, the width a page opened for chart k gets: from the suffix sums
// of footprint area and the widest narrow side.
std::vector<int> pageWidths(const Base& base, const PackOptions& o, int trial) {
  const auto& prep = base.prep;
  const auto& order = base.order;
  double remArea = 0;
  int remSide = 0;
  std::vector<int> widths(order.size(), 0);
  for (std::size_t k = order.size(); k-- > 0;) {
    const Mask& m = prep[order[k]].commit[0];
    remArea += double(prep[order[k]].grossTexels);
    remSide = std::max(remSide, o.rotations >= 2 ? std::min(m.w, m.h) : m.w);
    const int w = int(std::ceil(std::sqrt(remArea / kPageFill) * trialFactor(trial)));
    widths[k] = std::min(o.maxPageSize, roundUp(std::max(w, remSide), o.pageMultiple));
  }
  return widths;
}

// The CPU placement loop: per chart in order, the first page where a template fits, and there
// the minimum key over all valid candidates.
std::string placeCpu(const Job& job, const PackOptions& o, std::vector<Placed>& out,
                     std::vector<PageInfo>& info) {
  const auto& prep = job.base->prep;
  const auto& order = job.base->order;
  out.assign(order.size(), Placed{});
  std::vector<PageGrid> pages;
  for (std::size_t k = 0; k < order.size(); ++k) {
    const std::size_t ci = order[k];
    const Prepared& p = prep[ci];
    std::uint64_t best = detail::kNoKey;
    std::size_t pi = 0;
    for (; pi <= pages.size(); ++pi) {
      if (pi == pages.size()) pages.push_back(newPage(job.newPageW[k], o.maxPageSize));
      const PageGrid& g = pages[pi];
      best = searchPage(g, p.test);
      if (best != detail::kNoKey) break;
      if (pi + 1 == pages.size() && g.usedW == 0)
        return "pack: chart " + std::to_string(ci) + " does not fit an empty page (internal error)";
    }
    const int t = detail::keyTemplate(best);
    const Mask& cm = p.commit[std::size_t(t)];
    commit(pages[pi], cm, detail::keyX(best), detail::keyBottom(best) - cm.h);
    out[k] = Placed{std::uint32_t(pi), best};
  }
  info.clear();
  for (const auto& g : pages) info.push_back({g.wlimit, g.usedW, g.usedH});
  return {};
}

#ifdef CITYLOD_PACK_CUDA
detail::GpuJob gpuJob(const Job& job, const PackOptions& o) {
  detail::GpuJob g;
  g.hlimit = o.maxPageSize;
  g.newPageW = job.newPageW;
  if (job.base->dev) {
    g.dev = job.base->dev;
    for (std::size_t ci : job.base->order) {
      const Prepared& p = job.base->prep[ci];
      g.chartTmpl.push_back(std::int32_t(4 * (job.base->devFirst + ci)));
      g.chartTmpl.push_back(std::int32_t(p.commit.size()));
      g.boxArea += double(p.commit[0].w) * p.commit[0].h;
    }
    return g;
  }
  g.chartTmpl.push_back(0);
  for (std::size_t ci : job.base->order) {
    const Prepared& p = job.base->prep[ci];
    for (std::size_t t = 0; t < p.test.size(); ++t) {
      const Mask& m = p.test[t];
      detail::GpuTemplate d;
      d.w = m.w, d.h = m.h, d.words = m.words, d.keyRow = m.keyRow, d.keyOff = m.keyOff, d.keyLen = m.keyLen;
      d.testOff = std::int64_t(g.bits.size());
      g.bits.insert(g.bits.end(), m.bits.begin(), m.bits.end());
      d.commitOff = std::int64_t(g.bits.size());
      g.bits.insert(g.bits.end(), p.commit[t].bits.begin(), p.commit[t].bits.end());
      d.runOff = std::int64_t(g.runs.size());
      d.nruns = std::int32_t(m.runs.size());
      g.runs.insert(g.runs.end(), m.runs.begin(), m.runs.end());
      d.sq = m.sq, d.sqX = m.sqX, d.sqY = m.sqY;
      for (const Mask::Probe& pr : m.probes)
        if (d.nprobes < detail::kGpuProbes) {
          d.probe[d.nprobes][0] = pr.level, d.probe[d.nprobes][1] = pr.x, d.probe[d.nprobes][2] = pr.y;
          ++d.nprobes;
        }
      g.tmpl.push_back(d);
    }
    g.chartTmpl.push_back(std::int32_t(g.tmpl.size()));
  }
  return g;
}
#endif

void finish(const Job& job, const PackOptions& o, const std::vector<Placed>& placed, const std::vector<PageInfo>& pages,
            PackResult& res) {
  const auto& prep = job.base->prep;
  res.placements.assign(prep.size(), Placement{});
  for (std::size_t i = 0; i < prep.size(); ++i) {
    res.stats.scaledCharts += job.base->scaled[i];
    res.placements[i].scale = prep[i].frame.scale;
  }
  std::vector<std::size_t> pageTexels(pages.size(), 0);
  for (std::size_t k = 0; k < job.base->order.size(); ++k) {
    const std::size_t ci = job.base->order[k];
    const Prepared& p = prep[ci];
    const std::uint64_t best = placed[k].key;
    const int t = detail::keyTemplate(best);
    Placement& pl = res.placements[ci];
    pl.page = placed[k].page;
    pl.x = detail::keyX(best) + o.gutter;
    pl.y = detail::keyBottom(best) - p.commit[std::size_t(t)].h + o.gutter;
    pl.rotation = std::uint8_t(p.rotation[std::size_t(t)]);
    pageTexels[pl.page] += p.texels;
  }
  double net = 0, gross = 0, area = 0, own = 0;
  for (const auto& p : prep) {
    net += double(p.texels);
    gross += double(p.grossTexels);
    own += double(p.ownTexels);
  }
  res.stats.netBound = own > 0 ? net / own : 0;
  for (std::size_t pi = 0; pi < pages.size(); ++pi) {
    const int uw = pages[pi][1], uh = pages[pi][2];
    const int w = std::min(roundUp(uw, o.pageMultiple), std::max(o.maxPageSize, uw));
    const int h = std::min(roundUp(uh, o.pageMultiple), std::max(o.maxPageSize, uh));
    res.pageSizes.push_back({w, h});
    const double a = double(w) * double(h);
    area += a;
    res.stats.netPerPage.push_back(a > 0 ? double(pageTexels[pi]) / a : 0);
  }
  res.stats.chartTexels = std::size_t(net);
  res.stats.grossTexels = std::size_t(gross);
  res.stats.pageTexels = std::size_t(area);
  res.stats.netUtilization = area > 0 ? net / area : 0;
  res.stats.grossUtilization = area > 0 ? gross / area : 0;
}

std::vector<PackResult> packSets(const std::vector<const std::vector<Chart>*>& sets, const PackOptions& options) {
  std::vector<PackResult> results(sets.size());
  PackOptions o = options;
  o.gutter = std::max(0, o.gutter);
  o.pageMultiple = std::max(1, o.pageMultiple);
  auto failAll = [&](const std::string& e) {
    for (auto& r : results) r = PackResult{}, r.error = e;
    return results;
  };
  if (o.maxPageSize <= 2 * o.gutter + 1 || o.maxPageSize > (1 << 23))
    return failAll("pack: maxPageSize " + std::to_string(o.maxPageSize) + " leaves no room inside a gutter of " +
                   std::to_string(o.gutter));
  if (o.useCuda && !detail::cudaDevicePresent()) {
#ifdef CITYLOD_PACK_CUDA
    return failAll("pack: CUDA path requested but unusable: no CUDA device");
#else
    return failAll("pack: CUDA path requested but unusable: this build has no CUDA path (built without "
                   "CITYLOD_WITH_CUDA or nvcc)");
#endif
  }
  unsigned threads = o.threads ? o.threads : std::max(1u, std::thread::hardware_concurrency());
  // Chart preparation: at most 4 threads on the CPU path (its search uses the threads too); the
  // GPU path prepares on every thread it may use (the preparation is most of its host time).
  const unsigned prepThreads = o.useCuda ? threads : std::min(threads, 4u);
  const int trials = std::clamp(o.widthTrials, 1, 16);
  std::vector<std::shared_ptr<const Base>> bases;
#ifdef CITYLOD_PACK_CUDA
  if (o.useCuda) {
    const std::string e = prepareBasesGpu(sets, o, bases);
    if (!e.empty()) return failAll("pack: CUDA: " + e);
  }
#endif
  if (bases.empty())
    for (std::size_t i = 0; i < sets.size(); ++i) bases.push_back(prepareBase(*sets[i], o, prepThreads));
  std::vector<Job> jobs;
  for (std::size_t i = 0; i < sets.size(); ++i)
    for (int t = 0; t < trials; ++t) jobs.push_back(Job{bases[i], pageWidths(*bases[i], o, t), i});
  const std::size_t nj = jobs.size();
  std::vector<std::vector<Placed>> placed(nj);
  std::vector<std::vector<PageInfo>> pages(nj);
  std::vector<std::string> errors(nj);
  if (o.useCuda) {
#ifdef CITYLOD_PACK_CUDA
    std::vector<detail::GpuJob> g(nj);
    std::vector<detail::GpuJob*> gp;
    for (std::size_t i = 0; i < nj; ++i) {
      g[i] = gpuJob(jobs[i], o);
      gp.push_back(&g[i]);
    }
    const std::string e = detail::cudaPlace(gp);
    if (!e.empty()) return failAll("pack: CUDA: " + e);
    for (std::size_t i = 0; i < nj; ++i) {
      placed[i].resize(g[i].key.size());
      for (std::size_t k = 0; k < g[i].key.size(); ++k) placed[i][k] = Placed{g[i].page[k], g[i].key[k]};
      pages[i] = g[i].pages;
    }
#endif
  } else if (nj == 1) {
    errors[0] = placeCpu(jobs[0], o, placed[0], pages[0]);
  } else {
    // Many jobs (the queue, width trials): one job per thread at a time; results do not depend on the threads.
    std::atomic<std::size_t> next{0};
    auto work = [&] {
      for (std::size_t i; (i = next.fetch_add(1)) < nj;) errors[i] = placeCpu(jobs[i], o, placed[i], pages[i]);
    };
    std::vector<std::thread> ts;
    for (unsigned i = 1; i < std::min<std::size_t>(threads, nj); ++i) ts.emplace_back(work);
    work();
    for (auto& t : ts) t.join();
  }
  // Per set, the trial with the least page area (then fewest pages, then the first trial).
  std::vector<double> bestArea(sets.size(), 0);
  std::vector<std::size_t> bestPages(sets.size(), 0);
  std::vector<std::uint8_t> have(sets.size(), 0);
  for (std::size_t i = 0; i < nj; ++i) {
    const std::size_t si = jobs[i].set;
    if (!errors[i].empty()) {
      if (!have[si]) results[si] = PackResult{}, results[si].error = errors[i];
      continue;
    }
    PackResult r;
    finish(jobs[i], o, placed[i], pages[i], r);
    r.stats.usedCuda = o.useCuda;
    const double area = double(r.stats.pageTexels);
    if (!have[si] || area < bestArea[si] || (area == bestArea[si] && r.pageSizes.size() < bestPages[si])) {
      bestArea[si] = area;
      bestPages[si] = r.pageSizes.size();
      results[si] = std::move(r);
      have[si] = 1;
    }
  }
  return results;
}

}  // namespace

PackResult packCharts(const std::vector<Chart>& charts, const PackOptions& options) {
  return std::move(packSets({&charts}, options)[0]);
}

std::vector<PackResult> packChartSets(const std::vector<std::vector<Chart>>& sets, const PackOptions& options) {
  std::vector<const std::vector<Chart>*> p;
  for (const auto& s : sets) p.push_back(&s);
  return packSets(p, options);
}

#ifndef CITYLOD_PACK_CUDA
namespace detail {
bool cudaDevicePresent() { return false; }
}  // namespace detail
#endif

}  // namespace citylod::pack
