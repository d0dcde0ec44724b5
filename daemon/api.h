// The HTTP/JSON control API of fvv-captured (cpp-httplib), what the rig coordinator and a
// technician's browser talk to. docs/captured.md lists the endpoints.
//
// Security: binds to loopback by default. Any other address needs `api.token_file` (a file of
// mode 0600 or stricter holding the bearer token); with a token every request under /v1 and
// /metrics needs "Authorization: Bearer TOKEN" (else 401). The status page itself (GET /) holds no
// data and asks for the token in the browser. Request bodies over 64 KiB get 413, bad JSON 400,
// session names and file paths that are not identifiers (path traversal) 400, and a client that
// sends too slowly (slowloris) is cut off after 5 s. Every rejection is logged.
#pragma once

#include <atomic>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>

#include "core/daemon_config.h"
#include "core/result.h"
#include "daemon/host.h"

namespace httplib {
class Server;
}

namespace fvv::daemon {

class ApiServer {
 public:
  // Binds (kIo naming the address when the port is taken); kInvalidArgument for a non-loopback
  // bind without a token file.
  static Result<std::unique_ptr<ApiServer>> create(CaptureHost* host, const DaemonConfig::Api& api);
  ~ApiServer();
  // Serves on a thread of its own until stop().
  void start();
  void stop();
  int port() const { return port_; }

 private:
  ApiServer() = default;
  void routes();

  CaptureHost* host_ = nullptr;
  std::string token_;
  std::unique_ptr<httplib::Server> server_;
  int port_ = 0;
  std::thread thread_;
  std::atomic<bool> listen_returned_{false};
};

}  // namespace fvv::daemon
