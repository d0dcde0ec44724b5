// RigConfig: a rig of recording PCs as the coordinator sees it (fvv rig ... --rig RIG.toml),
// read from TOML. Every key is in docs/config.md; examples/rig-sim.toml is a commented example.
//
//   [rig]      name, trigger_host, clock_offset_warn_ms, process
//   [[hosts]]  name, address, port, token_file, cameras = [ids]
//
// Validation: host names and camera ids are identifiers, host names are unique, camera ids are
// unique across the whole rig (frame logs of one session share a folder), no two hosts share an
// address and port, trigger_host names one of the hosts; unknown keys are rejected. Errors name
// file, line and key (see core/config.h).
#pragma once

#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "core/daemon_config.h"
#include "core/result.h"

namespace fvv {

struct RigConfig {
  struct Host {
    std::string name;                  // the daemon's [daemon] name (an identifier)
    std::string address;               // host name or IP literal of its control API
    int port = kDefaultApiPort;        // TCP port of its control API
    std::filesystem::path token_file;  // bearer token file; empty = none
    std::vector<std::string> cameras;  // camera ids recorded by this host (at least one)
  };

  std::filesystem::path source;       // the file it was read from
  std::string name;                   // rig name (an identifier)
  std::string trigger_host;           // the host whose trigger role is generator
  double clock_offset_warn_ms = 1.0;  // warn when a host's clock is further off than this, ms
  // What `fvv rig collect` does with a complete session: "none" (print the command to run),
  // "exec" (start `fvv process SESSION` in the background, log in SESSION/process.log), or
  // "systemd" (systemctl start fvv-process@SESSION.service; the session must be collected into
  // /var/lib/fvv/sessions, where that unit looks).
  std::string process = "none";
  std::vector<Host> hosts;            // at least one

  const Host* find_host(std::string_view name) const;
  // The host that records this camera, or nullptr.
  const Host* host_of_camera(std::string_view camera_id) const;
};

// Reads and validates a rig config (errors: see core/config.h).
Result<RigConfig> load_rig_config(const std::filesystem::path& path);
// The same from text; relative paths are taken from the current folder.
Result<RigConfig> parse_rig_config(std::string_view toml_text, std::string source_name);

}  // namespace fvv
