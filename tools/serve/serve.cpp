// citylod_serve: a static file server on cpp-httplib for the viewer and one tileset.
// Path safety does not rely on httplib: every request path is checked segment by segment and
// then canonicalized (symlinks followed) and prefix-checked against its root.
#include "tools/serve/serve.h"

#include <httplib.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <iterator>
#include <sstream>
#include <vector>
#include <stdexcept>
#include <thread>
#include <utility>

namespace citylod::serve {
namespace fs = std::filesystem;

namespace {

bool isUnder(const fs::path& root, const fs::path& p) {
  auto r = root.begin(), re = root.end();
  auto q = p.begin(), qe = p.end();
  for (; r != re; ++r, ++q) {
    if (r->empty()) continue;  // a trailing separator of the root
    if (q == qe || *r != *q) return false;
  }
  return true;
}

fs::path canonicalDir(const std::string& dir, const char* what) {
  std::error_code ec;
  fs::path c = fs::canonical(dir, ec);
  if (ec || !fs::is_directory(c))
    throw std::runtime_error(std::string("serve: ") + what + " folder '" + dir + "' does not exist");
  return c;
}

/// A segment of the tileset folder that is never served: the build's own hidden files (the
/// LMDB store `.store/`, the lock, temporary files), and any other dot-name.
bool hiddenSegment(std::string_view relative) {
  size_t start = 0;
  while (start < relative.size()) {
    if (relative[start] == '.') return true;
    const size_t end = relative.find('/', start);
    if (end == std::string_view::npos) break;
    start = end + 1;
  }
  return false;
}

/// Whether `host` only reaches this machine.
bool loopbackHost(const std::string& host) {
  return host == "localhost" || host == "::1" || host.rfind("127.", 0) == 0;
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

}  // namespace

Resolved resolveUnder(const fs::path& canonicalRoot, std::string_view relative) {
  Resolved out;
  if (relative.empty()) return out;
  if (relative.front() == '/') {  // "/tiles//etc/passwd": an absolute path after the prefix
    out.status = ResolveStatus::Forbidden;
    return out;
  }
  // Segment checks before touching the file system.
  size_t start = 0;
  while (start <= relative.size()) {
    size_t end = relative.find('/', start);
    if (end == std::string_view::npos) end = relative.size();
    std::string_view seg = relative.substr(start, end - start);
    if (seg == ".." || seg == "." || seg.find('\\') != std::string_view::npos ||
        seg.find('\0') != std::string_view::npos || (seg.size() >= 2 && seg[1] == ':')) {
      out.status = ResolveStatus::Forbidden;
      return out;
    }
    start = end + 1;
  }
  const fs::path candidate = canonicalRoot / fs::path(std::string(relative));
  std::error_code ec;
  if (!fs::exists(candidate, ec)) return out;  // missing, or a dangling symlink
  fs::path real = fs::canonical(candidate, ec);
  if (ec) return out;
  if (!isUnder(canonicalRoot, real)) {  // a symlink that leads out of the root
    out.status = ResolveStatus::Forbidden;
    return out;
  }
  if (!fs::is_regular_file(real, ec)) return out;
  out.status = ResolveStatus::Ok;
  out.file = std::move(real);
  return out;
}

std::string contentTypeFor(const fs::path& file) {
  const std::string ext = lower(file.extension().string());
  if (ext == ".json" || ext == ".map") return "application/json";
  if (ext == ".glb") return "model/gltf-binary";
  if (ext == ".gltf") return "model/gltf+json";
  if (ext == ".js" || ext == ".mjs") return "text/javascript";
  if (ext == ".html" || ext == ".htm") return "text/html; charset=utf-8";
  if (ext == ".css") return "text/css";
  if (ext == ".jpg" || ext == ".jpeg") return "image/jpeg";
  if (ext == ".png") return "image/png";
  if (ext == ".webp") return "image/webp";
  if (ext == ".ktx2") return "image/ktx2";
  if (ext == ".wasm") return "application/wasm";
  // .b3dm .i3dm .pnts .cmpt .subtree .bin and anything unknown
  return "application/octet-stream";
}

std::string defaultViewerDir() { return CITYLOD_VIEWER_DIR; }
std::string defaultNodeModulesDir() { return CITYLOD_NODE_MODULES_DIR; }

struct Server::Impl {
  ServeOptions options;
  fs::path tilesRoot, viewerRoot, modulesRoot;
  httplib::Server http;
  std::thread thread;
  int port = 0;
  bool running = false;

  void sendFile(const fs::path& root, std::string_view relative, httplib::Response& res,
                bool tileset = false) const {
    const Resolved r = tileset && hiddenSegment(relative) ? Resolved{ResolveStatus::Forbidden, {}}
                                                          : resolveUnder(root, relative);
    if (r.status == ResolveStatus::Forbidden) {
      res.status = 403;
      res.set_content("403 forbidden\n", "text/plain");
      return;
    }
    std::error_code ec;
    const std::uintmax_t size = r.status == ResolveStatus::Ok ? fs::file_size(r.file, ec) : 0;
    auto in = r.status == ResolveStatus::Ok && !ec ? std::make_shared<std::ifstream>(r.file, std::ios::binary) : nullptr;
    if (!in || !*in) {
      res.status = 404;
      res.set_content("404 not found\n", "text/plain");
      return;
    }
    res.status = 200;
    res.set_header("X-Content-Type-Options", "nosniff");
    res.set_header("Cache-Control", "no-cache");
    // Streamed from the file in pieces of at most 256 KiB (a tile or a store-sized file is never
    // read whole into memory), through a provider of known length, not set_content: Debian's
    // httplib is built with Brotli and would compress every text/JavaScript/JSON body at quality
    // 11 (seconds for three.js), and the byte counts of the browser test are meant to be the
    // files' own sizes.
    res.set_content_provider(size_t(size), contentTypeFor(r.file).c_str(),
                             [in](size_t offset, size_t length, httplib::DataSink& sink) {
                               std::vector<char> buf(std::min<size_t>(length, 256u << 10));
                               in->clear();
                               in->seekg(std::streamoff(offset));
                               in->read(buf.data(), std::streamsize(buf.size()));
                               const auto got = size_t(in->gcount());
                               if (got == 0) return false;  // the file shrank under us
                               return sink.write(buf.data(), got);
                             });
  }

  void handle(const httplib::Request& req, httplib::Response& res) const {
    const std::string& path = req.path;  // already URL-decoded by httplib
    constexpr std::string_view kTiles = "/tiles/", kModules = "/node_modules/";
    std::string_view p(path);
    if (p.empty() || p.front() != '/') {
      res.status = 400;
      res.set_content("400 bad request\n", "text/plain");
      return;
    }
    if (p.substr(0, kTiles.size()) == kTiles) return sendFile(tilesRoot, p.substr(kTiles.size()), res, true);
    if (p.substr(0, kModules.size()) == kModules) {
      std::string_view rest = p.substr(kModules.size());
      const size_t slash = rest.find('/');
      const std::string_view pkg = rest.substr(0, slash);
      const bool allowed = slash != std::string_view::npos &&
                           std::find(std::begin(kServedPackages), std::end(kServedPackages), pkg) !=
                               std::end(kServedPackages);
      if (!allowed) {
        res.status = 404;
        res.set_content("404 not found\n", "text/plain");
        return;
      }
      std::error_code ec;
      const fs::path pkgRoot = fs::canonical(modulesRoot / std::string(pkg), ec);
      if (ec || !isUnder(modulesRoot, pkgRoot)) {
        res.status = 404;
        res.set_content("404 not found\n", "text/plain");
        return;
      }
      return sendFile(pkgRoot, rest.substr(slash + 1), res);
    }
    if (p == "/") return sendFile(viewerRoot, "index.html", res);
    return sendFile(viewerRoot, p.substr(1), res);
  }
};

Server::Server(const std::string& tilesetDir, ServeOptions options) : impl_(std::make_unique<Impl>()) {
  impl_->options = std::move(options);
  const ServeOptions& o = impl_->options;
  impl_->tilesRoot = canonicalDir(tilesetDir, "tileset");
  impl_->viewerRoot = canonicalDir(o.viewerDir.empty() ? defaultViewerDir() : o.viewerDir, "viewer");
  impl_->modulesRoot =
      canonicalDir(o.nodeModulesDir.empty() ? defaultNodeModulesDir() : o.nodeModulesDir, "node_modules");
  Impl* impl = impl_.get();
  // SO_REUSEADDR only: httplib's default also sets SO_REUSEPORT, with which a second server binds
  // a port another one is listening on (and the two share its connections).
  impl_->http.set_socket_options([](socket_t sock) {
    int yes = 1;
    ::setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, reinterpret_cast<const char*>(&yes), sizeof yes);
  });
  impl_->http.Get(".*", [impl](const httplib::Request& req, httplib::Response& res) { impl->handle(req, res); });
  if (o.logRequests) {
    impl_->http.set_logger([](const httplib::Request& req, const httplib::Response& res) {
      std::fprintf(stderr, "%s %s %d\n", req.method.c_str(), req.path.c_str(), res.status);
    });
  }
}

Server::~Server() { stop(); }

int Server::start() {
  Impl& s = *impl_;
  if (s.running) return s.port;
  const ServeOptions& o = s.options;
  if (o.port < 0 || o.port > 65535) throw std::runtime_error("serve: port out of range: " + std::to_string(o.port));
  if (o.port == 0) {
    s.port = s.http.bind_to_any_port(o.host.c_str());
    if (s.port <= 0) throw std::runtime_error("serve: cannot bind " + o.host + " on any port");
  } else {
    if (!s.http.bind_to_port(o.host.c_str(), o.port))
      throw std::runtime_error("serve: cannot bind " + o.host + ":" + std::to_string(o.port) +
                               " (is another server using the port? try --port)");
    s.port = o.port;
  }
  s.running = true;
  s.thread = std::thread([&s] { s.http.listen_after_bind(); });
  return s.port;
}

void Server::stop() {
  Impl& s = *impl_;
  if (!s.running) return;
  s.http.stop();
  if (s.thread.joinable()) s.thread.join();
  s.running = false;
}

int Server::port() const { return impl_->port; }

namespace {
std::atomic<bool> gStop{false};
extern "C" void onStopSignal(int) { gStop.store(true); }
}  // namespace

int serve(const std::string& tilesetDir, const ServeOptions& options) {
  try {
    Server server(tilesetDir, options);
    const int port = server.start();
    std::signal(SIGINT, onStopSignal);
    std::signal(SIGTERM, onStopSignal);
    if (!loopbackHost(options.host))
      std::cerr << "warning: serving on " << options.host
                << ", beyond loopback: anyone who can reach this machine can read the tileset\n";
    const std::string shownHost = options.host.find(':') != std::string::npos ? "[" + options.host + "]" : options.host;
    std::cout << "serving " << tilesetDir << " at http://" << shownHost << ":" << port
              << "/?tileset=/tiles/tileset.json (Ctrl-C stops)" << std::endl;
    while (!gStop.load()) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    server.stop();
    return 0;
  } catch (const std::exception& e) {
    std::cerr << e.what() << "\n";
    return 1;
  }
}

}  // namespace citylod::serve
