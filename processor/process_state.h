// SESSION/process.json: which offline stage ran on which inputs. `fvv process` writes it around
// every stage it runs; a stage run by hand (`fvv calibrate rig`, `silhouettes`, `track`,
// `texture`) on the session's own inputs and into its own outputs records itself there too, so
// that the next `fvv process` neither runs it again nor leaves the stages after it stale.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace fvv::cli {

// The files a stage reads that earlier stages (or a person running one by hand) write; a name
// ending in '/' is every file in that folder of the session.
std::vector<std::string> stage_inputs(const std::string& stage);

// Size, modification time and (up to 16 MiB) an FNV-1a hash of each of a stage's input files as
// they are now, by path in the session. The hash tells a copy that did not keep the times
// (cp -r) from a change.
nlohmann::ordered_json stage_fingerprint(const std::filesystem::path& session, const std::string& stage);

// The inputs that differ from those a stage's entry recorded when it ran, comma-separated
// ("" when none, or when the entry recorded none).
std::string changed_stage_inputs(const std::string& stage, const nlohmann::ordered_json& entry,
                                 const nlohmann::ordered_json& now);

// process.json as it is on disk. A file of another shape (edited by hand, cut off) is not
// trusted: what cannot be read is dropped with a warning from `who` naming the file, so those
// stages run again; nothing of it is an error.
nlohmann::ordered_json read_process_state(const std::filesystem::path& path, const char* who);

// A stage run by hand: the inputs are taken when it starts, and done() records the stage as
// done in process.json with them. A failure to write process.json is a warning (the stage's
// own output is whole; `fvv process` then runs it once more).
class HandRunRecord {
 public:
  HandRunRecord(std::filesystem::path session, std::string stage, std::string who);
  void done(const nlohmann::ordered_json& extra = nlohmann::ordered_json::object()) const;

 private:
  std::filesystem::path session_;
  std::string stage_;
  std::string who_;
  nlohmann::ordered_json inputs_;
  std::int64_t started_realtime_ns_;
  std::chrono::steady_clock::time_point t0_;
};

}  // namespace fvv::cli
