// A registry of backends by name (ARCHITECTURE.md: "a backend is chosen by name from a
// registry, so tests pick `sim` exactly the way a technician picks `aravis`"). Thread-safe.
#pragma once

#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace fvv {

template <typename Factory>
class Registry {
 public:
  explicit Registry(std::map<std::string, Factory, std::less<>> builtins)
      : factories_(std::move(builtins)) {}

  void add(std::string name, Factory factory) {
    std::lock_guard lock(mutex_);
    factories_[std::move(name)] = std::move(factory);
  }
  std::optional<Factory> find(std::string_view name) const {
    std::lock_guard lock(mutex_);
    auto it = factories_.find(name);
    if (it == factories_.end()) return std::nullopt;
    return it->second;
  }
  std::vector<std::string> names() const {
    std::lock_guard lock(mutex_);
    std::vector<std::string> out;
    for (const auto& [name, f] : factories_) out.push_back(name);
    return out;
  }
  // "a, b, c" for messages.
  std::string joined_names() const {
    std::string s;
    for (const auto& n : names()) s += (s.empty() ? "" : ", ") + n;
    return s;
  }

 private:
  mutable std::mutex mutex_;
  std::map<std::string, Factory, std::less<>> factories_;
};

}  // namespace fvv
