// citylod_serve: the static HTTP server behind `citylod serve TILESET`.
//
// Layout of what it serves (and nothing else):
//   /                 the viewer page (viewerDir/index.html)
//   /<file>           the viewer's own files (viewerDir/<file>: main.js, ...)
//   /tiles/<path>     the tileset folder, but no path with a segment starting with "." (the
//                     build's store `.store/`, its lock and temporary files are never served)
//   /node_modules/<package>/<path>
//                     the npm packages the viewer imports, only those named in kServedPackages
//
// Every request path is resolved under its root and refused (403) when it names "..", ".", a
// backslash or an absolute path, or when it resolves (symlinks followed) outside that root.
// Files are streamed in pieces, never read whole. Binds to loopback unless told otherwise (and
// warns when told otherwise); a port another server listens on is an error, not shared.
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <string_view>

namespace citylod::serve {

/// The npm packages served under /node_modules/ (what tools/viewer imports).
inline constexpr std::string_view kServedPackages[] = {"three", "3d-tiles-renderer"};

struct ServeOptions {
  /// Address to bind. Loopback by default; "0.0.0.0" exposes the tileset to the network.
  std::string host = "127.0.0.1";
  /// TCP port; 0 binds any free port (Server::start reports which).
  int port = 8080;
  /// Folder holding index.html and main.js. Empty: the source tree's tools/viewer.
  std::string viewerDir;
  /// The project's node_modules folder. Empty: the source tree's node_modules.
  std::string nodeModulesDir;
  /// Log one line per request to stderr.
  bool logRequests = false;
};

enum class ResolveStatus { Ok, Forbidden, NotFound };

struct Resolved {
  ResolveStatus status = ResolveStatus::NotFound;
  std::filesystem::path file;  ///< canonical path of a regular file when status is Ok
};

/// Resolves `relative` (a URL-decoded path below a route prefix, "a/b.glb") to a regular file
/// under `canonicalRoot` (which must already be canonical). Forbidden for "..", ".", empty
/// segments at the start (absolute paths), backslashes, NUL, and anything whose canonical path
/// (symlinks followed) leaves the root; NotFound when missing or not a regular file.
Resolved resolveUnder(const std::filesystem::path& canonicalRoot, std::string_view relative);

/// The Content-Type sent for a file, by extension (application/octet-stream when unknown).
std::string contentTypeFor(const std::filesystem::path& file);

/// The viewer and node_modules folders that an empty ServeOptions field stands for.
std::string defaultViewerDir();
std::string defaultNodeModulesDir();

/// A server running on a background thread; for `citylod serve` and for tests.
class Server {
 public:
  /// Throws std::runtime_error when a folder does not exist.
  Server(const std::string& tilesetDir, ServeOptions options);
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  /// Binds and starts serving; returns the bound port. Throws std::runtime_error when it
  /// cannot bind.
  int start();
  /// Stops serving and joins the thread; safe to call twice.
  void stop();
  int port() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Serves until SIGINT or SIGTERM; prints the address to stdout. Returns a process exit code
/// (non-zero, with the reason on stderr, when a folder is missing or the port cannot be bound).
int serve(const std::string& tilesetDir, const ServeOptions& options);

}  // namespace citylod::serve
