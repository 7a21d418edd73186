// A structural check of an LMDB 0.9 data file (data.mdb) before LMDB touches it: every page of
// every B-tree (the free-page list, the main tree and each named database) is read from the file
// and its header, node offsets, key and value sizes, child and overflow page numbers are checked
// against the page and the file, and no page is reachable twice or both in use and free.
//
// Why: LMDB trusts its pages. A page overwritten with garbage makes it read out of bounds
// (SIGSEGV, SIGBUS: caught by the store's fault guard) or, in a write transaction, copy the
// garbage page to the heap and write through its garbage offsets: heap corruption, found only at
// the next free(). The records' checksums catch damaged values; this catches damaged structure,
// so that no write ever runs on a damaged tree.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace citylod {

struct PageDamage {
  std::string where;   ///< "<database>/(structure)" or "data.mdb"
  std::string detail;  ///< what is wrong, with the page number
};

/// Checks `dataFile` (LMDB 0.9 on-disk format, the current meta page's trees, up to its last
/// page). std::nullopt when sound. Reads the file with pread (no map), so a short file cannot
/// fault here.
std::optional<PageDamage> checkLmdbPages(const std::string& dataFile);

}  // namespace citylod
