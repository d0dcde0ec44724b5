#include "daemon/api.h"

#include <sys/stat.h>

#include <httplib.h>

#include <chrono>
#include <fstream>
#include <optional>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/atomic_file.h"
#include "core/clock.h"
#include "core/daemon_config.h"
#include "core/identifier.h"
#include "core/image.h"
#include "core/log.h"
#include "core/session.h"
#include "daemon/status_page.h"

namespace fvv::daemon {
namespace {

namespace fs = std::filesystem;
constexpr std::size_t kMaxBody = 64 * 1024;

void send_json(httplib::Response& res, int status, const nlohmann::ordered_json& body) {
  res.status = status;
  res.set_content(body.dump(2) + "\n", "application/json");
}

void send_error(httplib::Response& res, int status, const std::string& message) {
  send_json(res, status, {{"error", message}});
}

int http_status(ErrorCode code) {
  switch (code) {
    case ErrorCode::kInvalidArgument:
    case ErrorCode::kParse:
    case ErrorCode::kOutOfRange:
      return 400;
    case ErrorCode::kNotFound:
      return 404;
    case ErrorCode::kBusy:
      return 409;
    case ErrorCode::kNoSpace:
      return 507;
    case ErrorCode::kUnsupported:
      return 501;
    case ErrorCode::kTimeout:
      return 504;
    default:
      return 500;
  }
}

// The request's JSON object body ({} when empty), or nullopt after answering 400.
std::optional<nlohmann::json> json_body(const httplib::Request& req, httplib::Response& res) {
  if (req.body.empty()) return nlohmann::json::object();
  nlohmann::json body;
  try {
    body = nlohmann::json::parse(req.body);
  } catch (const nlohmann::json::exception& e) {
    send_error(res, 400, std::string("the body is not JSON: ") + e.what());
    return std::nullopt;
  }
  if (!body.is_object()) {
    send_error(res, 400, "the body must be a JSON object");
    return std::nullopt;
  }
  return body;
}

bool constant_time_equal(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  unsigned char d = 0;
  for (std::size_t i = 0; i < a.size(); ++i) d |= static_cast<unsigned char>(a[i] ^ b[i]);
  return d == 0;
}

}  // namespace

Result<std::unique_ptr<ApiServer>> ApiServer::create(CaptureHost* host, const DaemonConfig::Api& api) {
  std::unique_ptr<ApiServer> s(new ApiServer());
  s->host_ = host;
  if (!api.token_file.empty()) {
    FVV_ASSIGN_OR_RETURN(s->token_, read_secret_file(api.token_file, "api.token_file"));
  } else if (!is_loopback_address(api.bind)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "api.bind = \"{}\" is reachable from the network: set api.token_file to a "
                      "file of mode 0600 holding a bearer token",
                      api.bind);
  }
  s->server_ = std::make_unique<httplib::Server>();
  httplib::Server& srv = *s->server_;
  // cpp-httplib 0.11's read timeout is per read, not per request: a client that sends a byte
  // every few seconds holds a worker for as long as it likes. 32 workers (not the default 8)
  // keep the API answering through a few such clients; docs/captured.md says how to fence the
  // port off for the rest.
  srv.new_task_queue = [] { return new httplib::ThreadPool(32); };
  srv.set_payload_max_length(kMaxBody);
  srv.set_read_timeout(5, 0);
  srv.set_write_timeout(10, 0);
  srv.set_keep_alive_max_count(100);
  srv.set_keep_alive_timeout(5);
  srv.set_logger([](const httplib::Request& req, const httplib::Response& res) {
    if (res.status >= 400) {
      spdlog::warn("api: {} {} from {}: {}", req.method, req.path, req.remote_addr, res.status);
    } else {
      spdlog::debug("api: {} {} from {}: {}", req.method, req.path, req.remote_addr, res.status);
    }
  });
  s->routes();
  if (api.port == 0) {
    s->port_ = srv.bind_to_any_port(api.bind);
    if (s->port_ <= 0) return make_error(ErrorCode::kIo, "api: cannot listen on {}", api.bind);
  } else {
    if (!srv.bind_to_port(api.bind, api.port)) {
      return make_error(ErrorCode::kIo, "api: cannot listen on {}:{} (in use, or not an address of this host)",
                        api.bind, api.port);
    }
    s->port_ = api.port;
  }
  return s;
}

ApiServer::~ApiServer() { stop(); }

void ApiServer::start() {
  listen_returned_ = false;
  thread_ = std::thread([this] {
    server_->listen_after_bind();
    listen_returned_ = true;
  });
  // cpp-httplib's stop() does nothing until the listening loop has begun (is_running): a stop
  // right after start (SIGTERM while the daemon starts) then left the thread in accept()
  // forever and stop() waiting for it. Return only once the loop runs (or has ended).
  while (!server_->is_running() && !listen_returned_) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
}

void ApiServer::stop() {
  if (server_) server_->stop();
  if (thread_.joinable()) thread_.join();
}

namespace {

// A session the daemon is recovering after a crash: its logs are being cut and indexed again,
// so neither its listing (sizes, checksums) nor its files hold still.
void send_recovering(httplib::Response& res, const std::string& id) {
  send_error(res, 409, "session '" + id + "' is being recovered after a crash (its logs are cut "
             "and indexed again): fetch it when the status no longer lists it under \"recovering\"");
}

}  // namespace

void ApiServer::routes() {
  httplib::Server& srv = *server_;
  const std::string token = token_;
  CaptureHost* host = host_;

  // Bearer token on everything but the page itself. Before either, before any body is read: a
  // chunked body is refused, since the server's body limit (kMaxBody) only applies to a
  // Content-Length (cpp-httplib 0.11 reads a chunked body whole, whatever its size).
  srv.set_pre_routing_handler([token](const httplib::Request& req, httplib::Response& res) {
    if (req.has_header("Transfer-Encoding")) {
      send_error(res, 411, "a request body must come with a Content-Length (chunked bodies are refused)");
      res.set_header("Connection", "close");
      return httplib::Server::HandlerResponse::Handled;
    }
    if (token.empty() || req.path == "/" || req.path == "/index.html") {
      return httplib::Server::HandlerResponse::Unhandled;
    }
    const std::string auth = req.get_header_value("Authorization");
    if (auth.rfind("Bearer ", 0) == 0 && constant_time_equal(auth.substr(7), token)) {
      return httplib::Server::HandlerResponse::Unhandled;
    }
    res.set_header("WWW-Authenticate", "Bearer");
    send_error(res, 401, "a bearer token is required (Authorization: Bearer ...)");
    return httplib::Server::HandlerResponse::Handled;
  });
  srv.set_exception_handler([](const httplib::Request&, httplib::Response& res, std::exception_ptr ep) {
    std::string what = "internal error";
    try {
      if (ep) std::rethrow_exception(ep);
    } catch (const std::exception& e) {
      what = e.what();
    } catch (...) {
    }
    send_error(res, 500, what);
  });

  srv.Get("/", [](const httplib::Request&, httplib::Response& res) {
    res.set_content(std::string(kStatusPageHtml), "text/html; charset=utf-8");
  });
  srv.Get("/v1/status", [host](const httplib::Request&, httplib::Response& res) {
    send_json(res, 200, host->status());
  });
  srv.Get("/metrics", [host](const httplib::Request&, httplib::Response& res) {
    res.set_content(host->metrics(), "text/plain; version=0.0.4");
  });
  srv.Post("/v1/preflight", [host](const httplib::Request& req, httplib::Response& res) {
    const auto body = json_body(req, res);
    if (!body) return;
    if (body->contains("seconds") && !(*body)["seconds"].is_number()) {
      return send_error(res, 400, "expected {\"seconds\": N}");
    }
    const double seconds = body->value("seconds", 60.0);
    if (!(seconds > 0 && seconds <= 86400)) return send_error(res, 400, "\"seconds\" must be in (0, 86400]");
    nlohmann::ordered_json report;
    const Status st = host->preflight(seconds, &report);
    if (!st.ok()) {
      report["error"] = st.error().message;
      return send_json(res, st.error().code == ErrorCode::kBusy ? 409 : 412, report);
    }
    send_json(res, 200, report);
  });
  srv.Post("/v1/takes", [host](const httplib::Request& req, httplib::Response& res) {
    std::string id;
    const auto body = json_body(req, res);
    if (!body) return;
    if (body->contains("session")) {
      if (!(*body)["session"].is_string()) return send_error(res, 400, "\"session\" must be a string");
      id = (*body)["session"].get<std::string>();
    }
    std::int64_t start_ns = 0;
    if (body->contains("trigger_start_realtime_ns")) {
      const auto& v = (*body)["trigger_start_realtime_ns"];
      if (!v.is_number_integer()) return send_error(res, 400, "\"trigger_start_realtime_ns\" must be an integer");
      start_ns = v.get<std::int64_t>();
      const std::int64_t now = realtime_ns();
      if (start_ns < now - 1'000'000'000LL || start_ns > now + 60'000'000'000LL) {
        return send_error(res, 400, "\"trigger_start_realtime_ns\" must be within 60 s from now (check the clocks)");
      }
    }
    if (id.empty()) id = default_take_id();
    if (auto st = host->start_take(id, start_ns); !st.ok()) {
      return send_error(res, http_status(st.error().code), st.error().message);
    }
    send_json(res, 201, {{"session", id}, {"state", "recording"}});
  });
  srv.Post("/v1/takes/stop", [host](const httplib::Request&, httplib::Response& res) {
    auto report = host->stop_take();
    if (!report.ok()) return send_error(res, http_status(report.error().code), report.error().message);
    send_json(res, 200, *report);
  });
  srv.Get("/v1/sessions", [host](const httplib::Request&, httplib::Response& res) {
    nlohmann::ordered_json list = nlohmann::ordered_json::array();
    std::error_code ec;
    for (const auto& entry : fs::directory_iterator(host->config().recording_root, ec)) {
      if (!entry.is_directory() || !check_identifier("session", entry.path().filename().string()).ok()) continue;
      auto s = Session::open(entry.path());
      if (!s.ok()) continue;
      list.push_back({{"id", s->info().id}, {"state", std::string(to_string(s->info().state))},
                      {"triggers", s->info().counts.triggers}});
    }
    send_json(res, 200, {{"sessions", list}});
  });
  // One session: its session.json, and the list of its files with sizes.
  srv.Get(R"(/v1/sessions/([^/]+))", [host](const httplib::Request& req, httplib::Response& res) {
    const std::string id = req.matches[1];
    if (auto st = check_identifier("session", id); !st.ok()) return send_error(res, 400, st.error().message);
    const fs::path folder = host->config().recording_root / id;
    if (host->recovering(id)) return send_recovering(res, id);
    const bool want_crc = req.get_param_value("crc32c") == "1";
    auto s = Session::open(folder);
    if (!s.ok()) return send_error(res, http_status(s.error().code), s.error().message);
    nlohmann::ordered_json files = nlohmann::ordered_json::array();
    std::error_code ec;
    for (auto it = fs::recursive_directory_iterator(folder, ec); it != fs::recursive_directory_iterator(); it.increment(ec)) {
      if (ec) break;
      if (!it->is_regular_file()) continue;
      const std::string rel = fs::relative(it->path(), folder).string();
      if (!session_relative_path(rel).ok()) continue;  // the reserve file and other hidden files
      nlohmann::ordered_json f = {{"path", rel}, {"bytes", it->file_size()}};
      if (want_crc) {
        auto crc = file_crc32c(it->path());
        if (crc.ok()) f["crc32c"] = *crc;
      }
      files.push_back(std::move(f));
    }
    auto json = read_file(s->session_json_path());
    send_json(res, 200, {{"session", nlohmann::ordered_json::parse(json.ok() ? *json : "{}")}, {"files", files}});
  });
  // A file of a session, with Range support (the coordinator resumes collection with it).
  srv.Get(R"(/v1/sessions/([^/]+)/files/(.+))", [host](const httplib::Request& req, httplib::Response& res) {
    const std::string id = req.matches[1];
    if (auto st = check_identifier("session", id); !st.ok()) return send_error(res, 400, st.error().message);
    auto rel = session_relative_path(req.matches[2].str());
    if (!rel.ok()) return send_error(res, 400, rel.error().message);
    if (host->recovering(id)) return send_recovering(res, id);
    const fs::path path = host->config().recording_root / id / *rel;
    std::error_code ec;
    if (!fs::is_regular_file(path, ec)) return send_error(res, 404, "no such file in session '" + id + "'");
    const std::uint64_t size = fs::file_size(path, ec);
    // One range (the coordinator resumes with "bytes=N-"): an end past the file is clamped to
    // it, a suffix range ("bytes=-N") is the last N bytes; a start past the end, or several
    // ranges, is 416. cpp-httplib 0.11 alone answered a start past the end with a 206 and a
    // length it could not send. The request is this server's (a non-const object in httplib's
    // request loop), so its range can be set to what is sent.
    if (!req.ranges.empty()) {
      auto& ranges = const_cast<httplib::Request&>(req).ranges;
      const auto n = static_cast<std::int64_t>(size);
      auto [first, last] = ranges.front();
      if (first == -1 && last > 0) {  // suffix
        first = std::max<std::int64_t>(0, n - last);
        last = n - 1;
      } else if (first >= 0 && (last == -1 || last >= n)) {
        last = n - 1;
      }
      if (ranges.size() != 1 || first < 0 || first >= n || last < first) {
        ranges.clear();  // the error's body is sent whole
        res.set_header("Content-Range", fmt::format("bytes */{}", size));
        return send_error(res, 416,
                          fmt::format("range '{}' is not one range inside the file's {} bytes",
                                      req.get_header_value("Range"), size));
      }
      ranges.front() = {first, last};
    }
    auto file = std::make_shared<std::ifstream>(path, std::ios::binary);
    if (!*file) return send_error(res, 500, "cannot open " + rel->string());
    res.set_content_provider(
        static_cast<std::size_t>(size), "application/octet-stream",
        [file](std::size_t offset, std::size_t length, httplib::DataSink& sink) {
          std::vector<char> buf(std::min<std::size_t>(length, 1 << 20));
          file->seekg(static_cast<std::streamoff>(offset));
          file->read(buf.data(), static_cast<std::streamsize>(buf.size()));
          const auto got = file->gcount();
          if (got <= 0) return false;
          return sink.write(buf.data(), static_cast<std::size_t>(got));
        });
  });
  srv.Get(R"(/v1/cameras/([^/]+)/preview\.jpg)", [host](const httplib::Request& req, httplib::Response& res) {
    const std::string id = req.matches[1];
    if (auto st = check_identifier("camera", id); !st.ok()) return send_error(res, 400, st.error().message);
    auto img = host->preview(id);
    if (!img.ok()) return send_error(res, 404, img.error().message);
    Image shown = std::move(*img);
    if (is_bayer(shown.format)) {
      auto rgb = demosaic(shown);
      if (!rgb.ok()) return send_error(res, 500, rgb.error().message);
      shown = std::move(*rgb);
    }
    cv::Mat m = as_mat(shown), bgr;
    if (shown.format == PixelFormat::kRgb8) {
      cv::cvtColor(m, bgr, cv::COLOR_RGB2BGR);
    } else {
      bgr = m;
    }
    std::vector<uchar> jpeg;
    cv::imencode(".jpg", bgr, jpeg, {cv::IMWRITE_JPEG_QUALITY, 80});
    res.set_header("Cache-Control", "no-store");
    res.set_content(std::string(jpeg.begin(), jpeg.end()), "image/jpeg");
  });
}

}  // namespace fvv::daemon
