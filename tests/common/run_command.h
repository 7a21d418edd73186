// Test support: run a shell command (the CLI, node) and capture its output and exit code.
#pragma once

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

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

/// Starts `program args...` (fork + execv, no shell) with stdout and stderr to `logFile`;
/// returns its PID (-1 when fork failed; the child exits 127 when execv fails).
inline pid_t startProcess(const std::filesystem::path& program, const std::vector<std::string>& args,
                          const std::filesystem::path& logFile) {
  std::vector<std::string> all{program.string()};
  all.insert(all.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    const int fd = ::open(logFile.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) {
      dup2(fd, 1);
      dup2(fd, 2);
      close(fd);
    }
    execv(argv[0], argv.data());
    _exit(127);
  }
  return pid;
}

/// A path single-quoted for the shell (the test paths hold no quote).
inline std::string q(const std::filesystem::path& p) { return "'" + p.string() + "'"; }

}  // namespace citylod::test_support
