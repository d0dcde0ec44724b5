#include "core/rig_config.h"

#include <map>
#include <set>

#include "core/config.h"
#include "core/identifier.h"

namespace fvv {

const RigConfig::Host* RigConfig::find_host(std::string_view host_name) const {
  for (const Host& h : hosts) {
    if (h.name == host_name) return &h;
  }
  return nullptr;
}

const RigConfig::Host* RigConfig::host_of_camera(std::string_view camera_id) const {
  for (const Host& h : hosts) {
    for (const std::string& c : h.cameras) {
      if (c == camera_id) return &h;
    }
  }
  return nullptr;
}

namespace {

Result<RigConfig::Host> read_host(const ConfigTable& t) {
  RigConfig::Host host;
  FVV_TRY(t.check_keys({"name", "address", "port", "token_file", "cameras"}));
  FVV_ASSIGN_OR_RETURN(host.name, t.get_identifier("name", "host name"));
  FVV_ASSIGN_OR_RETURN(host.address, t.get_string("address"));
  if (!is_ip_address(host.address) && !is_hostname(host.address)) {
    return t.error("address",
                   fmt::format("expected a host name or IP address, got \"{}\"", host.address));
  }
  FVV_ASSIGN_OR_RETURN(const std::int64_t port, t.get_int_or("port", host.port, 1, 65535));
  host.port = static_cast<int>(port);
  FVV_ASSIGN_OR_RETURN(const auto token, t.get_optional_path("token_file"));
  if (token) host.token_file = *token;
  FVV_ASSIGN_OR_RETURN(host.cameras, t.get_string_array("cameras"));
  if (host.cameras.empty()) {
    return t.error("cameras", "expected at least one camera id");
  }
  for (std::size_t i = 0; i < host.cameras.size(); ++i) {
    if (auto s = check_identifier("camera id", host.cameras[i]); !s.ok()) {
      return t.error("cameras", fmt::format("element {}: {}", i, s.error().message));
    }
  }
  return host;
}

Result<RigConfig> read_rig_config(const ConfigFile& file, std::filesystem::path source) {
  const ConfigTable root = file.root();
  FVV_TRY(root.check_keys({"rig", "hosts"}));
  RigConfig config;
  config.source = std::move(source);
  FVV_ASSIGN_OR_RETURN(const ConfigTable rig, root.get_table("rig"));
  FVV_TRY(rig.check_keys({"name", "trigger_host", "clock_offset_warn_ms", "process"}));
  FVV_ASSIGN_OR_RETURN(config.name, rig.get_identifier("name", "rig name"));
  FVV_ASSIGN_OR_RETURN(config.trigger_host, rig.get_identifier("trigger_host", "host name"));
  if (rig.has("clock_offset_warn_ms")) {
    FVV_ASSIGN_OR_RETURN(config.clock_offset_warn_ms,
                         rig.get_positive_double("clock_offset_warn_ms", 10000.0));
  }
  if (rig.has("process")) {
    FVV_ASSIGN_OR_RETURN(config.process, rig.get_choice("process", {"none", "exec", "systemd"}));
  }

  FVV_ASSIGN_OR_RETURN(const std::vector<ConfigTable> hosts, root.get_table_array("hosts", true));
  if (hosts.empty()) {
    return root.error("hosts", "expected at least one [[hosts]] table", ErrorCode::kNotFound);
  }
  std::map<std::string, std::string> camera_owner;  // camera id -> host name
  std::set<std::string> endpoints;
  for (const ConfigTable& t : hosts) {
    FVV_ASSIGN_OR_RETURN(RigConfig::Host host, read_host(t));
    if (config.find_host(host.name)) {
      return t.error("name", fmt::format("host name \"{}\" is used twice", host.name));
    }
    if (!endpoints.insert(fmt::format("{}:{}", host.address, host.port)).second) {
      return t.error("port",
                     fmt::format("another host already uses {} port {}", host.address, host.port));
    }
    for (const std::string& camera : host.cameras) {
      const auto [it, inserted] = camera_owner.emplace(camera, host.name);
      if (!inserted) {
        return t.error("cameras",
                       fmt::format("camera \"{}\" is already recorded by host \"{}\"; camera "
                                   "ids must be unique across the rig",
                                   camera, it->second));
      }
    }
    config.hosts.push_back(std::move(host));
  }
  if (!config.find_host(config.trigger_host)) {
    std::string names;
    for (const auto& h : config.hosts) names += (names.empty() ? "" : ", ") + h.name;
    return rig.error("trigger_host",
                     fmt::format("\"{}\" is not one of the hosts ({})", config.trigger_host, names),
                     ErrorCode::kNotFound);
  }
  return config;
}

}  // namespace

Result<RigConfig> load_rig_config(const std::filesystem::path& path) {
  FVV_ASSIGN_OR_RETURN(const ConfigFile file, ConfigFile::load(path));
  return read_rig_config(file, path);
}

Result<RigConfig> parse_rig_config(std::string_view toml_text, std::string source_name) {
  FVV_ASSIGN_OR_RETURN(const ConfigFile file, ConfigFile::parse(toml_text, source_name));
  return read_rig_config(file, source_name);
}

}  // namespace fvv
