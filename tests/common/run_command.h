// Test support: run a shell command (the CLI, node) and capture its output and exit code.
#pragma once

#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <string>

namespace citylod::test_support {

struct CmdResult {
  int code = -1;    ///< exit status; -1 when the command could not run or was killed
  std::string out;  ///< stdout and stderr together
};

/// Runs `cmd` through the shell with stderr folded into stdout.
inline CmdResult run(const std::string& cmd) {
  CmdResult r;
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf{};
  while (std::fgets(buf.data(), int(buf.size()), p)) r.out += buf.data();
  const int st = pclose(p);
  r.code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

/// A path single-quoted for the shell (the test paths hold no quote).
inline std::string q(const std::filesystem::path& p) { return "'" + p.string() + "'"; }

}  // namespace citylod::test_support
