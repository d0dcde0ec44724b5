// Test helper: an umockdev testbed in this process with ioctl handlers, for the hardware
// backends' tests (gpiod, usb, v4l2) on a machine without the hardware or even the kernel
// drivers (shared/FACTS.md: umockdev emulates /dev nodes and their ioctls through its preload
// library, which must be loaded into the tested process: umockdev-wrapper).
//
// Threads: the handlers run on the bed's own GLib main-loop thread (umockdev answers a client's
// ioctl there while the client blocks in ioctl()), so a handler may be called at any time from
// that thread; tests share state with it under a mutex.
#pragma once

#include <gtest/gtest.h>
#include <umockdev.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <functional>
#include <future>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

namespace fvv::hwtest {

// For a test's main(): re-executes this program under umockdev-wrapper unless its preload
// library is already loaded. Returns only when it is (or exits 77, CTest's skip code, when
// umockdev is not installed: `apt-get install umockdev libumockdev-dev`).
inline void ensure_umockdev_preload(int argc, char** argv) {
  const char* preload = std::getenv("LD_PRELOAD");
  if (preload && std::strstr(preload, "libumockdev-preload")) return;
  // Listing the tests (gtest_discover_tests at build time) needs no devices.
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--gtest_list_tests") == 0) return;
  }
  if (std::getenv("FVV_UMOCKDEV_REEXEC")) {
    std::fprintf(stderr, "umockdev-wrapper did not preload libumockdev-preload; skipping\n");
    std::exit(77);
  }
  setenv("FVV_UMOCKDEV_REEXEC", "1", 1);
  std::vector<char*> args{const_cast<char*>("umockdev-wrapper")};
  for (int i = 0; i < argc; ++i) args.push_back(argv[i]);
  args.push_back(nullptr);
  execvp("umockdev-wrapper", args.data());
  std::fprintf(stderr, "umockdev-wrapper not found (apt-get install umockdev); skipping\n");
  std::exit(77);
}

// One ioctl, as a handler sees it: the request number and the argument's memory (a copy of
// the client's struct, written back when the handler returns).
struct Ioctl {
  unsigned long request = 0;
  UMockdevIoctlClient* client = nullptr;
  UMockdevIoctlData* arg = nullptr;
  // The argument struct (resolved on first use).
  template <typename T>
  T* data() {
    if (!resolved_) {
      GError* error = nullptr;
      resolved_ = umockdev_ioctl_data_resolve(arg, 0, sizeof(T), &error);
      if (error) g_error_free(error);
    }
    return resolved_ ? reinterpret_cast<T*>(resolved_->data) : nullptr;
  }
  // A client buffer that the argument struct points to at `offset` (e.g. a USB URB's buffer).
  std::uint8_t* pointee(UMockdevIoctlData* parent, std::size_t offset, std::size_t len) {
    GError* error = nullptr;
    UMockdevIoctlData* d = umockdev_ioctl_data_resolve(parent, offset, len, &error);
    if (error) g_error_free(error);
    return d ? d->data : nullptr;
  }
  UMockdevIoctlData* resolved() const { return resolved_; }

 private:
  UMockdevIoctlData* resolved_ = nullptr;
};

// A handler returns the ioctl's result: 0 (or a count), or -1 with `*err` set.
using IoctlHandler = std::function<long(Ioctl&, int* err)>;

class UmockdevBed {
 public:
  UmockdevBed() {
    bed_ = umockdev_testbed_new();
    ctx_ = g_main_context_new();
    loop_ = g_main_loop_new(ctx_, FALSE);
    thread_ = std::thread([this] {
      g_main_context_push_thread_default(ctx_);
      g_main_loop_run(loop_);
      g_main_context_pop_thread_default(ctx_);
    });
  }
  ~UmockdevBed() {
    for (auto& [dev, h] : handlers_) {
      run_in_loop([&] { umockdev_testbed_detach_ioctl(bed_, dev.c_str(), nullptr); });
    }
    g_main_loop_quit(loop_);
    thread_.join();
    for (auto& [dev, h] : handlers_) g_object_unref(h.base);
    g_main_loop_unref(loop_);
    g_main_context_unref(ctx_);
    g_object_unref(bed_);
  }
  UmockdevBed(const UmockdevBed&) = delete;
  UmockdevBed& operator=(const UmockdevBed&) = delete;

  UMockdevTestbed* get() const { return bed_; }
  std::string root() const {
    gchar* r = umockdev_testbed_get_root_dir(bed_);
    std::string s(r);
    g_free(r);
    return s;
  }
  std::string sys() const {
    gchar* r = umockdev_testbed_get_sys_dir(bed_);
    std::string s(r);
    g_free(r);
    return s;
  }

  // Adds devices from an umockdev-record style description; false (and a test failure) on error.
  bool add_from_string(const std::string& description) {
    GError* error = nullptr;
    const bool ok = umockdev_testbed_add_from_string(bed_, description.c_str(), &error);
    if (error) {
      ADD_FAILURE() << "umockdev: " << error->message;
      g_error_free(error);
    }
    return ok;
  }

  // Answers every ioctl on `devnode` ("/dev/gpiochip0") with `handler` (read() with `on_read`
  // when given: it gets the read's buffer as `Ioctl::arg` and returns the byte count).
  void attach(const std::string& devnode, IoctlHandler handler, IoctlHandler on_read = nullptr) {
    auto& h = handlers_[devnode];
    h.on_ioctl = std::move(handler);
    h.on_read = std::move(on_read);
    h.base = umockdev_ioctl_base_new();
    g_signal_connect(h.base, "handle-ioctl", G_CALLBACK(&UmockdevBed::on_ioctl), &h);
    if (h.on_read) g_signal_connect(h.base, "handle-read", G_CALLBACK(&UmockdevBed::on_read), &h);
    run_in_loop([&] {
      GError* error = nullptr;
      umockdev_testbed_attach_ioctl(bed_, devnode.c_str(), h.base, &error);
      if (error) {
        ADD_FAILURE() << "umockdev attach " << devnode << ": " << error->message;
        g_error_free(error);
      }
    });
  }

 private:
  struct Handler {
    UMockdevIoctlBase* base = nullptr;
    IoctlHandler on_ioctl, on_read;
  };

  static gboolean complete(UMockdevIoctlClient* client, const IoctlHandler& fn, bool is_read) {
    Ioctl io;
    io.request = is_read ? 0 : umockdev_ioctl_client_get_request(client);
    io.client = client;
    io.arg = umockdev_ioctl_client_get_arg(client);
    int err = 0;
    const long r = fn(io, &err);
    umockdev_ioctl_client_complete(client, r, err);
    return TRUE;
  }
  static gboolean on_ioctl(UMockdevIoctlBase*, UMockdevIoctlClient* client, gpointer self) {
    return complete(client, static_cast<Handler*>(self)->on_ioctl, false);
  }
  static gboolean on_read(UMockdevIoctlBase*, UMockdevIoctlClient* client, gpointer self) {
    return complete(client, static_cast<Handler*>(self)->on_read, true);
  }

  // Runs `fn` on the loop thread (umockdev binds a handler to the caller's main context).
  void run_in_loop(const std::function<void()>& fn) {
    struct Call {
      const std::function<void()>* fn;
      std::promise<void> done;
    } call{&fn, {}};
    g_main_context_invoke(
        ctx_,
        [](gpointer p) -> gboolean {
          auto* c = static_cast<Call*>(p);
          (*c->fn)();
          c->done.set_value();
          return G_SOURCE_REMOVE;
        },
        &call);
    call.done.get_future().wait();
  }

  UMockdevTestbed* bed_ = nullptr;
  GMainContext* ctx_ = nullptr;
  GMainLoop* loop_ = nullptr;
  std::thread thread_;
  std::map<std::string, Handler> handlers_;
};

}  // namespace fvv::hwtest
