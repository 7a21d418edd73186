// Test support: a build's output folder as path -> (size, FNV-1a 64 of the bytes), and the
// differences of two such listings; for the tests that require a rerun or a resumed build to
// equal a fresh one byte for byte.
#pragma once

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <utility>

#include "engine/core/record_io.h"

namespace citylod::test_support {

using OutputHashes = std::map<std::string, std::pair<std::uintmax_t, std::uint64_t>>;

/// Every output file that must be byte-identical across runs: relative path -> (size, FNV-1a 64).
/// Left out, because they legitimately differ between runs of the same build:
///   report.json          wall/CPU seconds, peak RSS, per-run item and skip counts
///   config.resolved.yaml the absolute output path and the thread count
///   trace*.json          timestamps of the work items (only written with --trace)
///   .store/              the LMDB environment: page layout depends on commit order and history
///   *.log                a test's captured stdout/stderr of each run
///   .lock                the output folder's lock (the PID of a build while it runs; a killed
///                        run leaves its PID, a finished one leaves it empty)
/// tileset.json and every content file (.glb/.b3dm) are compared.
inline OutputHashes hashOutput(const std::filesystem::path& dir) {
  namespace fs = std::filesystem;
  OutputHashes out;
  for (auto it = fs::recursive_directory_iterator(dir); it != fs::recursive_directory_iterator(); ++it) {
    const fs::path rel = fs::relative(it->path(), dir);
    const std::string top = rel.begin()->string();
    if (it->is_directory()) {
      if (top == ".store") it.disable_recursion_pending();
      continue;
    }
    const std::string name = rel.filename().string();
    if (top == ".store" || name == "report.json" || name == "config.resolved.yaml" || name == ".lock" ||
        name.rfind("trace", 0) == 0 || rel.extension() == ".log")
      continue;
    std::ifstream in(it->path(), std::ios::binary);
    std::stringstream s;
    s << in.rdbuf();
    const std::string bytes = s.str();
    out[rel.generic_string()] = {bytes.size(), record::fnv(bytes)};
  }
  return out;
}

/// The differences between two listings, one line each (empty when equal).
inline std::string diffOutputs(const OutputHashes& want, const OutputHashes& got) {
  std::ostringstream o;
  for (const auto& [p, h] : want) {
    auto it = got.find(p);
    if (it == got.end()) o << "  missing: " << p << "\n";
    else if (it->second != h) o << "  differs: " << p << " (" << h.first << " vs " << it->second.first << " bytes)\n";
  }
  for (const auto& [p, h] : got)
    if (!want.count(p)) o << "  extra:   " << p << "\n";
  return o.str();
}

}  // namespace citylod::test_support
