// LMDB 0.9 on-disk layout (mdb.c, 64-bit builds), as checked here:
//   page header (16 bytes): u64 pgno, u16 pad, u16 flags (P_BRANCH 1, P_LEAF 2, P_OVERFLOW 4,
//   P_META 8, P_LEAF2 0x20), then u16 lower, u16 upper (or u32 overflow page count); then u16
//   node offsets (lower - 16) / 2 of them.
//   node (8 bytes + key + data): u16 lo, u16 hi, u16 flags, u16 ksize; a branch node's child page
//   is lo | hi << 16 | flags << 32; a leaf node's data size is lo | hi << 16, inline unless
//   F_BIGDATA (1): then an 8-byte overflow page number; F_SUBDATA (2): a 48-byte MDB_db record.
//   meta page (pages 0 and 1, the one with the larger txnid is current): after the header u32
//   magic 0xBEEFC0DE, u32 version 1, u64 address, u64 mapsize, MDB_db free (48 bytes), MDB_db
//   main, u64 last page, u64 txnid. MDB_db: u32 pad (the page size, in the free db), u16 flags,
//   u16 depth, u64 branch, leaf, overflow pages, u64 entries, u64 root (~0: empty).
#include "storage/page_check.h"

#include <fcntl.h>
#include <unistd.h>

#include <cstring>
#include <string_view>
#include <vector>

namespace citylod {

namespace {

constexpr std::uint32_t kMagic = 0xBEEFC0DE;
constexpr std::size_t kHeader = 16, kNode = 8, kDbSize = 48;
constexpr std::uint16_t kBranch = 0x01, kLeaf = 0x02, kOverflow = 0x04, kMeta = 0x08, kLeaf2 = 0x20, kSubP = 0x40;
constexpr std::uint16_t kBigData = 0x01, kSubData = 0x02, kDupData = 0x04;
constexpr std::uint64_t kInvalid = ~std::uint64_t(0);

template <class T>
T get(const std::uint8_t* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

struct Walker {
  int fd = -1;
  std::uint64_t psize = 0, pages = 0;
  std::vector<std::uint8_t> used;  ///< 1: in a tree, 2: free
  std::optional<PageDamage> bad;

  bool fail(const std::string& where, const std::string& detail) {
    if (!bad) bad = PageDamage{where, detail};
    return false;
  }
  bool read(std::uint64_t pgno, std::vector<std::uint8_t>& buf, std::uint64_t count = 1) {
    buf.resize(psize * count);
    const ssize_t n = ::pread(fd, buf.data(), buf.size(), off_t(pgno * psize));
    return n == ssize_t(buf.size());
  }
  bool claim(std::uint64_t pgno, const std::string& where, const char* what) {
    if (pgno < 2 || pgno >= pages)
      return fail(where, std::string(what) + " page " + std::to_string(pgno) + " outside the file's " + std::to_string(pages) + " pages");
    if (used[pgno]) return fail(where, "page " + std::to_string(pgno) + " reached twice");
    used[pgno] = 1;
    return true;
  }

  /// Walks the tree of `db` from `pgno`; `named` collects the main tree's named databases.
  bool tree(std::uint64_t pgno, const std::string& db, int depth, std::vector<std::pair<std::string, std::uint64_t>>* named) {
    const std::string where = db + "/(structure)";
    if (depth > 32) return fail(where, "deeper than 32 levels");
    if (!claim(pgno, where, "tree")) return false;
    std::vector<std::uint8_t> p;
    if (!read(pgno, p)) return fail(where, "page " + std::to_string(pgno) + " cannot be read");
    const std::string at = " (page " + std::to_string(pgno) + ")";
    if (get<std::uint64_t>(p.data()) != pgno) return fail(where, "page header names page " + std::to_string(get<std::uint64_t>(p.data())) + at);
    const std::uint16_t flags = get<std::uint16_t>(p.data() + 10) & (kBranch | kLeaf | kOverflow | kMeta | kLeaf2 | kSubP);
    if (flags != kBranch && flags != kLeaf) return fail(where, "page flags " + std::to_string(flags) + at);
    const std::uint16_t lower = get<std::uint16_t>(p.data() + 12), upper = get<std::uint16_t>(p.data() + 14);
    if (lower < kHeader || lower > upper || upper > psize || (lower - kHeader) % 2)
      return fail(where, "free space bounds " + std::to_string(lower) + ".." + std::to_string(upper) + at);
    const std::size_t n = (lower - kHeader) / 2;
    if (flags == kBranch && n == 0) return fail(where, "empty branch page" + at);
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t off = get<std::uint16_t>(p.data() + kHeader + 2 * i);
      if (off < upper || off + kNode > psize) return fail(where, "node " + std::to_string(i) + " offset " + std::to_string(off) + at);
      const std::uint8_t* node = p.data() + off;
      const std::uint64_t lo = get<std::uint16_t>(node), hi = get<std::uint16_t>(node + 2), nf = get<std::uint16_t>(node + 4);
      const std::size_t ksize = get<std::uint16_t>(node + 6);
      if (off + kNode + ksize > psize) return fail(where, "node " + std::to_string(i) + " key size " + std::to_string(ksize) + at);
      if (flags == kBranch) {
        if (!tree(lo | hi << 16 | nf << 32, db, depth + 1, named)) return false;
        continue;
      }
      const std::uint64_t dsize = lo | hi << 16;
      const std::size_t data = off + kNode + ksize;
      if (nf & ~std::uint64_t(kBigData | kSubData | kDupData)) return fail(where, "node flags " + std::to_string(nf) + at);
      if (nf & kDupData) return fail(where, "duplicate-sorted data in a database without it" + at);
      if (nf & kBigData) {
        if (data + 8 > psize) return fail(where, "node " + std::to_string(i) + " overflow page number past the page" + at);
        const std::uint64_t op = get<std::uint64_t>(p.data() + data);
        if (op < 2 || op >= pages) return fail(where, "overflow page " + std::to_string(op) + " outside the file" + at);
        std::vector<std::uint8_t> o;
        if (!read(op, o)) return fail(where, "overflow page " + std::to_string(op) + " cannot be read");
        const std::uint64_t count = get<std::uint32_t>(o.data() + 12);
        if (get<std::uint64_t>(o.data()) != op || (get<std::uint16_t>(o.data() + 10) & kOverflow) == 0 || count == 0 ||
            op + count > pages || dsize > count * psize - kHeader)
          return fail(where, "overflow page " + std::to_string(op) + " header (" + std::to_string(count) + " pages for " +
                                 std::to_string(dsize) + " bytes)" + at);
        for (std::uint64_t q = op; q < op + count; ++q)
          if (!claim(q, where, "overflow")) return false;
        continue;
      }
      if (data + dsize > psize) return fail(where, "node " + std::to_string(i) + " value size " + std::to_string(dsize) + at);
      if (nf & kSubData) {
        if (!named || dsize != kDbSize) return fail(where, "a named database inside a named database" + at);
        const std::string name(reinterpret_cast<const char*>(node + kNode), ksize);
        named->emplace_back(name, get<std::uint64_t>(p.data() + data + 40));
      }
    }
    return true;
  }

  /// The free-page list: keys are txnids, values u64 count then that many page numbers.
  bool freeList(std::uint64_t root) {
    if (root == kInvalid) return true;
    // Walk its tree first (checks and claims its own pages), then read its records.
    if (!tree(root, "free", 0, nullptr)) return false;
    std::vector<std::uint64_t> stack{root};
    std::vector<std::uint8_t> p;
    while (!stack.empty()) {
      const std::uint64_t pg = stack.back();
      stack.pop_back();
      if (!read(pg, p)) return fail("free/(structure)", "page cannot be read");
      const std::uint16_t flags = get<std::uint16_t>(p.data() + 10);
      const std::size_t n = (get<std::uint16_t>(p.data() + 12) - kHeader) / 2;
      for (std::size_t i = 0; i < n; ++i) {
        const std::uint8_t* node = p.data() + get<std::uint16_t>(p.data() + kHeader + 2 * i);
        const std::uint64_t lo = get<std::uint16_t>(node), hi = get<std::uint16_t>(node + 2), nf = get<std::uint16_t>(node + 4);
        const std::size_t ksize = get<std::uint16_t>(node + 6);
        if (flags & kBranch) {
          stack.push_back(lo | hi << 16 | nf << 32);
          continue;
        }
        std::vector<std::uint8_t> big;
        const std::uint8_t* data = node + kNode + ksize;
        std::uint64_t dsize = lo | hi << 16;
        if (nf & kBigData) {
          const std::uint64_t op = get<std::uint64_t>(data);
          if (!read(op, big)) return fail("free/(structure)", "overflow unreadable");
          const std::uint64_t count = get<std::uint32_t>(big.data() + 12);
          if (!read(op, big, count)) return fail("free/(structure)", "overflow unreadable");
          data = big.data() + kHeader;
        }
        if (dsize < 8 || dsize % 8) return fail("free/(structure)", "free-page record of " + std::to_string(dsize) + " bytes");
        const std::uint64_t count = get<std::uint64_t>(data);
        if (count != dsize / 8 - 1) return fail("free/(structure)", "free-page record lists " + std::to_string(count) + " pages in " + std::to_string(dsize) + " bytes");
        for (std::uint64_t j = 1; j <= count; ++j) {
          const std::uint64_t f = get<std::uint64_t>(data + 8 * j);
          if (f < 2 || f >= pages) return fail("free/(structure)", "free page " + std::to_string(f) + " outside the file");
          if (used[f] == 1) return fail("free/(structure)", "page " + std::to_string(f) + " is both free and in use");
          if (used[f] == 2) return fail("free/(structure)", "page " + std::to_string(f) + " listed free twice");
          used[f] = 2;
        }
      }
    }
    return true;
  }
};

}  // namespace

std::optional<PageDamage> checkLmdbPages(const std::string& dataFile) {
  Walker w;
  w.fd = ::open(dataFile.c_str(), O_RDONLY | O_CLOEXEC);
  if (w.fd < 0) return std::nullopt;  // no file: LMDB says what is wrong
  struct Close {
    int fd;
    ~Close() { ::close(fd); }
  } close{w.fd};
  // The two meta pages (their size is the page size, read from the first one's free db pad).
  std::uint8_t head[kHeader + 136];
  std::uint64_t best = 0, psize = 0, lastPg = 0, freeRoot = 0, mainRoot = 0;
  bool any = false;
  for (int m = 0; m < 2; ++m) {
    const off_t at = m == 0 ? 0 : off_t(psize ? psize : 4096);
    if (::pread(w.fd, head, sizeof head, at) != ssize_t(sizeof head)) return PageDamage{"data.mdb", "meta page " + std::to_string(m) + " cannot be read"};
    const std::uint8_t* meta = head + kHeader;
    if (get<std::uint32_t>(meta) != kMagic || get<std::uint32_t>(meta + 4) != 1)
      return PageDamage{"data.mdb", "meta page " + std::to_string(m) + " is not an LMDB meta page"};
    const std::uint64_t ps = get<std::uint32_t>(meta + 24);
    if (m == 0) psize = ps;
    if (ps != psize || ps < 512 || ps > 65536 || (ps & (ps - 1))) return PageDamage{"data.mdb", "page size " + std::to_string(ps)};
    const std::uint64_t txnid = get<std::uint64_t>(meta + 128);
    if (!any || txnid > best) {
      any = true;
      best = txnid;
      freeRoot = get<std::uint64_t>(meta + 24 + 40);
      mainRoot = get<std::uint64_t>(meta + 24 + kDbSize + 40);
      lastPg = get<std::uint64_t>(meta + 120);
    }
  }
  w.psize = psize;
  w.pages = lastPg + 1;
  const off_t end = ::lseek(w.fd, 0, SEEK_END);
  if (end < 0 || std::uint64_t(end) < w.pages * psize)
    return PageDamage{"data.mdb", "truncated: " + std::to_string(end) + " bytes, its map needs " + std::to_string(w.pages * psize)};
  w.used.assign(w.pages, 0);
  std::vector<std::pair<std::string, std::uint64_t>> named;
  if (mainRoot != kInvalid && !w.tree(mainRoot, "main", 0, &named)) return w.bad;
  for (const auto& [name, root] : named)
    if (root != kInvalid && !w.tree(root, name, 0, nullptr)) return w.bad;
  if (!w.freeList(freeRoot)) return w.bad;
  return std::nullopt;
}

}  // namespace citylod
