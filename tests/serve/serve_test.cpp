// citylod_serve: path escapes are refused, content types are right, loopback by default.
// Requests go over a raw socket so the request target reaches the server exactly as written
// (an HTTP client library would normalise or re-encode it).
#include "tools/serve/serve.h"

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <ifaddrs.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

namespace fs = std::filesystem;
using citylod::serve::ResolveStatus;
using citylod::serve::ServeOptions;
using citylod::serve::Server;

namespace {

struct Reply {
  int status = 0;
  std::string contentType;
  std::string body;
  std::string head;
};

// One HTTP/1.1 request with `target` sent verbatim; status 0 when the connection failed.
Reply rawGet(const std::string& ip, int port, const std::string& target, const std::string& extraHeaders = "") {
  Reply r;
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return r;
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  ::inet_pton(AF_INET, ip.c_str(), &addr.sin_addr);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    ::close(fd);
    return r;
  }
  const std::string req =
      "GET " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n" + extraHeaders + "\r\n";
  if (::send(fd, req.data(), req.size(), 0) != static_cast<ssize_t>(req.size())) {
    ::close(fd);
    return r;
  }
  std::string all;
  char buf[4096];
  ssize_t n;
  while ((n = ::recv(fd, buf, sizeof buf, 0)) > 0) all.append(buf, static_cast<size_t>(n));
  ::close(fd);
  if (all.rfind("HTTP/1.1 ", 0) != 0) return r;
  r.status = std::stoi(all.substr(9, 3));
  const size_t headEnd = all.find("\r\n\r\n");
  const std::string head = all.substr(0, headEnd);
  r.head = head;
  const size_t ct = head.find("Content-Type: ");
  if (ct != std::string::npos) r.contentType = head.substr(ct + 14, head.find("\r\n", ct) - ct - 14);
  if (headEnd != std::string::npos) r.body = all.substr(headEnd + 4);
  return r;
}

void writeFile(const fs::path& p, const std::string& text) {
  fs::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << text;
}

// A sandbox: root/tiles (served), root/viewer, root/node_modules/{three,gltf-validator}, and a
// secret next to them that must never be served.
class ServeTest : public ::testing::Test {
 protected:
  fs::path root, tiles, viewer, modules;
  std::unique_ptr<Server> server;
  int port = 0;

  void SetUp() override {
    root = fs::path(CITYLOD_TEST_TMP) / ("serve_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(root);
    tiles = root / "tiles";
    viewer = root / "viewer";
    modules = root / "node_modules";
    writeFile(root / "secret.txt", "SECRET");
    writeFile(root / "outside" / "secret.txt", "SECRET");
    writeFile(tiles / "tileset.json", "{\"asset\":{\"version\":\"1.1\"}}");
    writeFile(tiles / "0" / "0.glb", "glTF....");
    writeFile(tiles / "0" / "0.b3dm", "b3dm....");
    writeFile(tiles / "t.jpg", "jpg");
    writeFile(tiles / "t.png", "png");
    writeFile(tiles / "t.webp", "webp");
    writeFile(tiles / "d.wasm", "wasm");
    writeFile(viewer / "index.html", "<!doctype html>");
    writeFile(viewer / "main.js", "export {};");
    writeFile(modules / "three" / "build" / "three.module.js", "export {};");
    writeFile(modules / "gltf-validator" / "package.json", "{}");
    fs::create_directory_symlink(root / "outside", tiles / "escape_dir");
    fs::create_symlink(root / "secret.txt", tiles / "escape_file.json");
    fs::create_symlink(tiles / "tileset.json", tiles / "inside_link.json");
    ServeOptions o;
    o.port = 0;
    o.viewerDir = viewer.string();
    o.nodeModulesDir = modules.string();
    server = std::make_unique<Server>(tiles.string(), o);
    port = server->start();
    ASSERT_GT(port, 0) << "port 0 must bind some free port and report it";
  }
  void TearDown() override { server.reset(); }

  Reply get(const std::string& target) { return rawGet("127.0.0.1", port, target); }
};

TEST_F(ServeTest, ServesTilesViewerAndAllowedModules) {
  Reply r = get("/tiles/tileset.json");
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(r.body, "{\"asset\":{\"version\":\"1.1\"}}") << "body must be the file's bytes";
  EXPECT_EQ(get("/").body, "<!doctype html>") << "/ is the viewer page";
  EXPECT_EQ(get("/main.js").status, 200);
  EXPECT_EQ(get("/node_modules/three/build/three.module.js").status, 200);
  EXPECT_EQ(get("/tiles/inside_link.json").status, 200) << "a symlink that stays inside the root is fine";
  EXPECT_EQ(get("/tiles/missing.json").status, 404);
  EXPECT_EQ(get("/tiles/0").status, 404) << "folders are not listed";
}

TEST_F(ServeTest, RefusesDotDotTraversal) {
  for (const char* t : {"/tiles/../secret.txt", "/tiles/0/../../secret.txt", "/tiles/../../etc/passwd",
                        "/../secret.txt", "/tiles/./tileset.json", "/node_modules/three/../gltf-validator/package.json",
                        "/tiles/..\\secret.txt"}) {
    Reply r = get(t);
    EXPECT_TRUE(r.status == 403 || r.status == 400) << t << " gave " << r.status;
    EXPECT_EQ(r.body.find("SECRET"), std::string::npos) << t;
  }
}

TEST_F(ServeTest, RefusesPercentEncodedTraversal) {
  for (const char* t : {"/tiles/%2e%2e/secret.txt", "/tiles/%2E%2E/secret.txt", "/tiles/..%2fsecret.txt",
                        "/tiles/%2e%2e%2fsecret.txt", "/tiles/0%2f..%2f..%2fsecret.txt", "/%2e%2e/secret.txt"}) {
    Reply r = get(t);
    EXPECT_TRUE(r.status == 403 || r.status == 404) << t << " gave " << r.status;
    EXPECT_EQ(r.body.find("SECRET"), std::string::npos) << t;
  }
  EXPECT_EQ(get("/tiles/%2e%2e/secret.txt").status, 403) << "decoded '..' must be refused, not looked up";
}

TEST_F(ServeTest, RefusesAbsolutePaths) {
  const std::string secret = (root / "secret.txt").string();
  for (const std::string& t : std::vector<std::string>{"/tiles/" + secret, "/tiles/%2f" + secret.substr(1), "/tiles//etc/passwd",
                              "//etc/passwd", "/" + secret}) {
    Reply r = get(t);
    EXPECT_TRUE(r.status == 403 || r.status == 404) << t << " gave " << r.status;
    EXPECT_EQ(r.body.find("SECRET"), std::string::npos) << t;
    EXPECT_EQ(r.body.find("root:"), std::string::npos) << t;
  }
  EXPECT_EQ(get("/tiles//etc/passwd").status, 403);
}

TEST_F(ServeTest, RefusesSymlinkEscapes) {
  EXPECT_EQ(get("/tiles/escape_dir/secret.txt").status, 403) << "folder symlink leading out of the root";
  EXPECT_EQ(get("/tiles/escape_file.json").status, 403) << "file symlink leading out of the root";
}

TEST_F(ServeTest, ServesOnlyListedPackages) {
  EXPECT_EQ(get("/node_modules/gltf-validator/package.json").status, 404);
  EXPECT_EQ(get("/node_modules/three").status, 404);
  EXPECT_EQ(get("/node_modules/").status, 404);
}

TEST_F(ServeTest, SendsContentTypes) {
  EXPECT_EQ(get("/tiles/tileset.json").contentType, "application/json");
  EXPECT_EQ(get("/tiles/0/0.glb").contentType, "model/gltf-binary");
  EXPECT_EQ(get("/tiles/0/0.b3dm").contentType, "application/octet-stream");
  EXPECT_EQ(get("/tiles/t.jpg").contentType, "image/jpeg");
  EXPECT_EQ(get("/tiles/t.png").contentType, "image/png");
  EXPECT_EQ(get("/tiles/t.webp").contentType, "image/webp");
  EXPECT_EQ(get("/tiles/d.wasm").contentType, "application/wasm");
  EXPECT_EQ(get("/main.js").contentType, "text/javascript");
  EXPECT_EQ(get("/").contentType, "text/html; charset=utf-8");
}

TEST_F(ServeTest, SendsFilesUncompressed) {
  // Debian's httplib would Brotli-compress JSON and JavaScript at quality 11 (seconds per file).
  const std::string js(200000, 'x');
  writeFile(viewer / "big.js", js);
  Reply r = rawGet("127.0.0.1", port, "/big.js", "Accept-Encoding: gzip, deflate, br\r\n");
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(r.head.find("Content-Encoding"), std::string::npos) << r.head;
  EXPECT_EQ(r.body, js);
}

TEST_F(ServeTest, NeverServesTheStoreOrOtherHiddenFiles) {
  writeFile(tiles / ".store" / "data.mdb", "LMDB");
  writeFile(tiles / ".lock", "1234");
  writeFile(tiles / "tiles" / ".x.glb.tmp", "partial");
  EXPECT_EQ(get("/tiles/.store/data.mdb").status, 403);
  EXPECT_EQ(get("/tiles/.lock").status, 403);
  EXPECT_EQ(get("/tiles/tiles/.x.glb.tmp").status, 403);
  EXPECT_EQ(get("/tiles/%2Estore/data.mdb").status, 403) << "percent-encoded";
  EXPECT_EQ(get("/tiles/tileset.json").status, 200);
}

TEST_F(ServeTest, StreamsLargeFilesByteForByte) {
  std::string big(3u << 20, '\0');
  for (std::size_t i = 0; i < big.size(); ++i) big[i] = char((i * 2654435761u) >> 13);
  writeFile(tiles / "big.glb", big);
  const Reply r = get("/tiles/big.glb");
  EXPECT_EQ(r.status, 200);
  EXPECT_NE(r.head.find("Content-Length: " + std::to_string(big.size())), std::string::npos) << r.head;
  EXPECT_TRUE(r.body == big) << "body of " << r.body.size() << " bytes differs";
}

TEST_F(ServeTest, APortInUseIsAnErrorNotShared) {
  ServeOptions o;
  o.port = port;  // the fixture's server listens there
  o.viewerDir = viewer.string();
  o.nodeModulesDir = modules.string();
  Server second(tiles.string(), o);
  try {
    second.start();
    FAIL() << "a second server bound port " << port;
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("cannot bind"), std::string::npos) << e.what();
  }
  EXPECT_EQ(get("/tiles/tileset.json").status, 200);
}

TEST(Serve, DefaultsToLoopback) {
  EXPECT_EQ(ServeOptions{}.host, "127.0.0.1");
}

TEST_F(ServeTest, NotReachableOnOtherInterfaces) {
  // Connect to every non-loopback IPv4 address of this machine: the default bind must refuse.
  ifaddrs* list = nullptr;
  ASSERT_EQ(::getifaddrs(&list), 0);
  int tried = 0;
  for (ifaddrs* a = list; a; a = a->ifa_next) {
    if (!a->ifa_addr || a->ifa_addr->sa_family != AF_INET) continue;
    char ip[INET_ADDRSTRLEN];
    ::inet_ntop(AF_INET, &reinterpret_cast<sockaddr_in*>(a->ifa_addr)->sin_addr, ip, sizeof ip);
    if (std::string(ip).rfind("127.", 0) == 0) continue;
    ++tried;
    EXPECT_EQ(rawGet(ip, port, "/tiles/tileset.json").status, 0) << "reachable on " << ip;
  }
  ::freeifaddrs(list);
  EXPECT_EQ(get("/tiles/tileset.json").status, 200);
  if (tried == 0) GTEST_SKIP() << "no non-loopback IPv4 interface to try";
}

TEST(Serve, ResolveUnderChecksSegments) {
  const fs::path r = fs::canonical(fs::path(CITYLOD_TEST_TMP));
  EXPECT_EQ(citylod::serve::resolveUnder(r, "..").status, ResolveStatus::Forbidden);
  EXPECT_EQ(citylod::serve::resolveUnder(r, "a/../b").status, ResolveStatus::Forbidden);
  EXPECT_EQ(citylod::serve::resolveUnder(r, "/etc/passwd").status, ResolveStatus::Forbidden);
  EXPECT_EQ(citylod::serve::resolveUnder(r, "C:/x").status, ResolveStatus::Forbidden);
  EXPECT_EQ(citylod::serve::resolveUnder(r, "").status, ResolveStatus::NotFound);
  EXPECT_EQ(citylod::serve::resolveUnder(r, "no/such/file").status, ResolveStatus::NotFound);
}

TEST(Serve, MissingFolderThrows) {
  ServeOptions o;
  o.port = 0;
  EXPECT_THROW(Server("/nonexistent/citylod/tiles", o), std::runtime_error);
}

}  // namespace
