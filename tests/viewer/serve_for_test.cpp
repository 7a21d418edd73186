// serve_for_test TILESET_DIR [VIEWER_DIR NODE_MODULES_DIR]: citylod_serve on a free loopback port
// for the browser test. Prints "PORT <n>" on its own line once it listens, then serves until its
// standard input closes (the test script that spawned it ended) or it gets SIGTERM.
#include "tools/serve/serve.h"

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <iostream>

int main(int argc, char** argv) {
  if (argc != 2 && argc != 4) {
    std::cerr << "usage: serve_for_test TILESET_DIR [VIEWER_DIR NODE_MODULES_DIR]\n";
    return 2;
  }
  try {
    citylod::serve::ServeOptions o;
    o.port = 0;
    o.logRequests = std::getenv("CITYLOD_SERVE_LOG") != nullptr;
    if (argc == 4) {
      o.viewerDir = argv[2];
      o.nodeModulesDir = argv[3];
    }
    citylod::serve::Server server(argv[1], o);
    std::cout << "PORT " << server.start() << std::endl;
    while (std::cin.get() != EOF) {
    }
    server.stop();
    return 0;
  } catch (const std::exception& e) {
    std::cerr << e.what() << "\n";
    return 1;
  }
}
