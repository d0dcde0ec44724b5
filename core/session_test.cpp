#include "core/session.h"

#include <gtest/gtest.h>

#include "core/test_temp_dir.h"
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/session_recover.h"

namespace fvv {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

using fvv::testing::TempDir;

// Two hosts, three cameras of different formats, values that do not print short.
SessionInfo sample_info() {
  SessionInfo s;
  s.id = "take-001";
  s.rig = "studio_a";
  s.cameras = {
      {"cam0", "SN-0001", "aravis", 1920, 1200, PixelFormat::kBayerRggb8, 25.000000001},
      {"cam1", "SN 0002 (left)", "v4l2", 640, 480, PixelFormat::kMono8, 30.0},
      {"cam2", "SIM-2", "sim", 320, 240, PixelFormat::kRgb8, 12.5},
  };
  s.hosts = {{"cap1", {"cam0", "cam1"}}, {"cap2", {"cam2"}}};
  s.trigger = {"gpiod", "/dev/gpiochip0:17", 25.000000001};
  s.state = SessionState::kComplete;
  s.counts.triggers = 18446744073709551615u;  // the largest count survives
  s.counts.cameras = {{"cam0", {1500, 0}}, {"cam1", {1498, 2}}, {"cam2", {0, 0}}};
  return s;
}

// Catches a writer and reader that disagree on any field, round a number, or reorder cameras.
TEST(SessionJson, RoundTripsEveryField) {
  const SessionInfo info = sample_info();
  ASSERT_TRUE(info.check().ok()) << info.check().error().message;
  const std::string text = format_session_json(info);
  auto back = parse_session_json(text, "session.json");
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_EQ(*back, info);
  EXPECT_EQ(format_session_json(*back), text);
  // Keys in the documented order: version first, counts last.
  EXPECT_LT(text.find("\"version\""), text.find("\"id\""));
  EXPECT_LT(text.find("\"state\""), text.find("\"counts\""));
  for (SessionState s : {SessionState::kRecording, SessionState::kComplete, SessionState::kAborted,
                         SessionState::kRecovered}) {
    SessionInfo i = info;
    i.state = s;
    EXPECT_EQ(parse_session_json(format_session_json(i), "x").value().state, s);
  }
}

// Catches a validation rule that is missing, or an error that does not name the file and the
// key: each case breaks one rule in an otherwise valid document.
TEST(SessionJson, RejectsEveryInvalidDocumentNamingFileAndKey) {
  struct Case {
    const char* what;
    std::function<void(json&)> mutate;
    const char* message;  // expected part of the message, after "take/session.json: "
  };
  const std::vector<Case> cases = {
      {"missing key", [](json& d) { d.erase("rig"); }, "key 'rig': missing key"},
      {"unknown key", [](json& d) { d["cameraz"] = 1; }, "key 'cameraz': unknown key"},
      {"unknown camera key", [](json& d) { d["cameras"][1]["gain"] = 1; },
       "key 'cameras[1].gain': unknown key"},
      {"missing camera key", [](json& d) { d["cameras"][2].erase("fps"); },
       "key 'cameras[2].fps': missing key"},
      {"version type", [](json& d) { d["version"] = "1"; },
       "key 'version': expected the integer 1"},
      {"newer version", [](json& d) { d["version"] = 2; }, "key 'version': version 2 is newer"},
      {"bad session id", [](json& d) { d["id"] = "take 1"; }, "key 'id': session id 'take 1'"},
      {"session id type", [](json& d) { d["id"] = 5; },
       "key 'id': expected a string, got the number 5"},
      {"bad rig", [](json& d) { d["rig"] = "../x"; }, "key 'rig': rig name '../x'"},
      {"no cameras", [](json& d) { d["cameras"] = json::array(); },
       "key 'cameras': the session has no cameras"},
      {"cameras type", [](json& d) { d["cameras"] = json::object(); },
       "key 'cameras': expected an array"},
      {"camera not an object", [](json& d) { d["cameras"][0] = 3; },
       "key 'cameras[0]': expected an object"},
      {"bad camera id", [](json& d) { d["cameras"][0]["id"] = ""; },
       "key 'cameras[0].id': camera id is empty"},
      {"duplicate camera", [](json& d) { d["cameras"][2]["id"] = "cam0"; },
       "key 'cameras[2].id': camera id 'cam0' appears more than once"},
      {"empty serial", [](json& d) { d["cameras"][1]["serial"] = ""; }, "key 'cameras[1].serial'"},
      {"bad backend", [](json& d) { d["cameras"][1]["backend"] = "v4l2 "; },
       "key 'cameras[1].backend': camera backend"},
      {"width string", [](json& d) { d["cameras"][1]["width"] = "640"; },
       "key 'cameras[1].width': expected an integer 1..65535 (pixels), got the string \"640\""},
      {"height zero", [](json& d) { d["cameras"][1]["height"] = 0; }, "key 'cameras[1].height'"},
      {"width float", [](json& d) { d["cameras"][0]["width"] = 19.5; }, "key 'cameras[0].width'"},
      {"pixel format", [](json& d) { d["cameras"][0]["pixel_format"] = "bayer_rg8"; },
       "key 'cameras[0].pixel_format': unknown pixel format 'bayer_rg8'"},
      {"fps zero", [](json& d) { d["cameras"][0]["fps"] = 0; },
       "key 'cameras[0].fps': expected a rate"},
      {"fps type", [](json& d) { d["cameras"][0]["fps"] = nullptr; },
       "key 'cameras[0].fps': expected a number, got null"},
      {"no hosts", [](json& d) { d["hosts"] = json::array(); },
       "key 'hosts': the session has no hosts"},
      {"host name", [](json& d) { d["hosts"][1]["name"] = "cap/2"; },
       "key 'hosts[1].name': host name"},
      {"duplicate host", [](json& d) { d["hosts"][1]["name"] = "cap1"; },
       "key 'hosts[1].name': host 'cap1' appears more than once"},
      {"host unknown camera", [](json& d) { d["hosts"][1]["cameras"][0] = "cam9"; },
       "key 'hosts[1].cameras[0]': camera 'cam9' is not in 'cameras' (cameras: cam0, cam1, cam2)"},
      {"camera on two hosts", [](json& d) { d["hosts"][1]["cameras"].push_back("cam1"); },
       "key 'hosts[1].cameras[1]': camera 'cam1' is on host 'cap1' already"},
      {"camera on no host", [](json& d) { d["hosts"][1]["cameras"] = json::array(); },
       "key 'cameras[2].id': camera 'cam2' is on no host"},
      {"host camera type", [](json& d) { d["hosts"][0]["cameras"][0] = 1; },
       "key 'hosts[0].cameras[0]': expected a string"},
      {"trigger key", [](json& d) { d["trigger"].erase("device"); },
       "key 'trigger.device': missing key"},
      {"trigger backend", [](json& d) { d["trigger"]["backend"] = ""; }, "key 'trigger.backend'"},
      {"trigger fps", [](json& d) { d["trigger"]["fps"] = -25; },
       "key 'trigger.fps': expected a rate"},
      {"state", [](json& d) { d["state"] = "done"; }, "key 'state': unknown session state 'done'"},
      {"negative count", [](json& d) { d["counts"]["triggers"] = -1; },
       "key 'counts.triggers': expected an integer >= 0"},
      {"count float", [](json& d) { d["counts"]["cameras"]["cam1"]["dropped"] = 1.5; },
       "key 'counts.cameras.cam1.dropped': expected an integer >= 0"},
      {"counts for unknown camera",
       [](json& d) {
         d["counts"]["cameras"]["cam7"] = {{"frames", 1}, {"dropped", 0}};
       },
       "key 'counts.cameras.cam7': camera 'cam7' is not in 'cameras'"},
      {"counts missing a camera", [](json& d) { d["counts"]["cameras"].erase("cam2"); },
       "key 'counts.cameras': no counts for camera 'cam2'"},
      {"counts type", [](json& d) { d["counts"]["cameras"] = json::array(); },
       "key 'counts.cameras': expected an object"},
      {"top level", [](json& d) { d = json::array(); }, "expected a JSON object at the top"},
  };
  const json valid = json::parse(format_session_json(sample_info()));
  for (const Case& c : cases) {
    json doc = valid;
    c.mutate(doc);
    auto r = parse_session_json(doc.dump(), "take/session.json");
    ASSERT_FALSE(r.ok()) << c.what;
    EXPECT_EQ(r.error().code, ErrorCode::kParse) << c.what;
    EXPECT_EQ(r.error().message.rfind("take/session.json: ", 0), 0u) << r.error().message;
    EXPECT_NE(r.error().message.find(c.message), std::string::npos)
        << c.what << ": " << r.error().message;
  }
  auto syntax = parse_session_json("{\"id\": ", "s.json");
  ASSERT_FALSE(syntax.ok());
  EXPECT_NE(syntax.error().message.find("s.json: not valid JSON"), std::string::npos);
}

// Catches a Session that puts logs anywhere but the documented layout, opens a log of another
// camera without noticing, or writes session.json non-atomically / with the wrong id.
TEST(Session, KnowsTheFolderLayoutAndOpensLogsByCameraId) {
  TempDir dir;
  const fs::path folder = dir.path() / "take-001";
  auto created = Session::create(folder, sample_info());
  ASSERT_TRUE(created.ok()) << created.error().message;
  auto session = Session::open(folder);
  ASSERT_TRUE(session.ok()) << session.error().message;
  EXPECT_EQ(session->info(), sample_info());
  EXPECT_EQ(session->log_path("cam1").value(), folder / "cam1.frames");
  EXPECT_EQ(session->log_path("cam1", LogKind::kBackground).value(),
            folder / "background" / "cam1.frames");
  EXPECT_EQ(session->log_path("cam1", LogKind::kCalibration).value(),
            folder / "calibration" / "cam1.frames");
  EXPECT_EQ(session->log_path("cam2", LogKind::kSilhouettes).value(),
            folder / "silhouettes" / "cam2.frames");
  EXPECT_EQ(session->log_path("cam2", LogKind::kTrueMasks).value(),
            folder / "truth" / "masks" / "cam2.frames");
  EXPECT_EQ(session->true_mask_path("cam2"), folder / "truth" / "masks" / "cam2.frames");
  EXPECT_EQ(session->log_header("cam2", LogKind::kTrueMasks).value().format, FrameFormat::kMask1);
  // Every kind's name parses back to it (`fvv export --log NAME`), and kLogKinds (what
  // parse_log_kind and the CLI's --log list go through) holds every kind.
  const std::vector<LogKind> all = {LogKind::kTake, LogKind::kBackground, LogKind::kCalibration,
                                    LogKind::kSilhouettes, LogKind::kTrueMasks};
  EXPECT_EQ(std::vector<LogKind>(kLogKinds.begin(), kLogKinds.end()), all);
  for (LogKind k : all) {
    EXPECT_EQ(parse_log_kind(to_string(k)).value(), k) << to_string(k);
  }
  EXPECT_FALSE(parse_log_kind("truth").ok());
  EXPECT_EQ(session->calibration_json_path(), folder / "calibration.json");
  EXPECT_EQ(session->truth_folder(), folder / "truth");
  auto unknown = session->log_path("cam9");
  ASSERT_FALSE(unknown.ok());
  EXPECT_EQ(unknown.error().code, ErrorCode::kNotFound);
  EXPECT_NE(
      unknown.error().message.find("no camera 'cam9' in the session (cameras: cam0, cam1, cam2)"),
      std::string::npos);

  // A background log of cam1 and a silhouette log of cam2, written and read through the session.
  {
    auto w = session->create_log("cam1", LogKind::kBackground);
    ASSERT_TRUE(w.ok()) << w.error().message;
    FrameRecordMeta m;
    m.trigger_index = 4;
    ASSERT_TRUE((*w)->append(m, std::vector<std::uint8_t>(640 * 480, 9)).ok());
    ASSERT_TRUE((*w)->close().ok());
    auto s = session->create_log("cam2", LogKind::kSilhouettes);
    ASSERT_TRUE(s.ok()) << s.error().message;
    EXPECT_EQ((*s)->header().format, FrameFormat::kMask1);
    BitMask mask(320, 240);
    mask.set_span(100, 10, 20);
    ASSERT_TRUE((*s)->append(m, mask).ok());
    ASSERT_TRUE((*s)->close().ok());
  }
  auto r = session->open_log("cam1", LogKind::kBackground);
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ((*r)->frame_count(), 1u);
  EXPECT_EQ((*r)->meta(0).trigger_index, 4u);
  auto masks = session->open_log("cam2", LogKind::kSilhouettes);
  ASSERT_TRUE(masks.ok()) << masks.error().message;
  EXPECT_EQ((*masks)->read_mask(0).value().count(), 10u);
  auto absent = session->open_log("cam0");
  ASSERT_FALSE(absent.ok());
  EXPECT_EQ(absent.error().code, ErrorCode::kNotFound);
  EXPECT_NE(absent.error().message.find("camera 'cam0' has no take frame log"), std::string::npos);

  // A log of the wrong camera under cam0's name.
  fs::copy_file(folder / "background" / "cam1.frames", folder / "cam0.frames");
  auto mismatch = session->open_log("cam0");
  ASSERT_FALSE(mismatch.ok());
  EXPECT_EQ(mismatch.error().code, ErrorCode::kCorrupt);
  EXPECT_NE(mismatch.error().message.find("holds camera 'cam1' 640x480 mono8 frames, but "
                                          "session.json says camera 'cam0' is 1920x1200 "
                                          "bayer_rggb8"),
            std::string::npos)
      << mismatch.error().message;

  // update() rewrites session.json; the id cannot change.
  SessionInfo next = session->info();
  next.state = SessionState::kRecovered;
  next.counts.cameras["cam1"].frames = 7;
  ASSERT_TRUE(session->update(next).ok());
  EXPECT_EQ(read_session_json(folder / "session.json").value(), next);
  next.id = "other";
  EXPECT_EQ(session->update(next).error().code, ErrorCode::kInvalidArgument);
  for (const auto& entry : fs::directory_iterator(folder)) {
    EXPECT_EQ(entry.path().filename().string().find(".tmp."), std::string::npos)
        << "temporary file left behind: " << entry.path();
  }
}

// Catches open/create errors that do not say what is wrong: missing folder, a folder without
// session.json, a session folder that already has files, invalid info.
TEST(Session, OpenAndCreateErrorsNameTheProblem) {
  TempDir dir;
  auto missing = Session::open(dir.path() / "nope");
  EXPECT_EQ(missing.error().code, ErrorCode::kNotFound);
  EXPECT_NE(missing.error().message.find("no such session folder"), std::string::npos);
  auto no_json = Session::open(dir.path());
  EXPECT_EQ(no_json.error().code, ErrorCode::kNotFound);
  EXPECT_NE(no_json.error().message.find("no session.json"), std::string::npos);
  ASSERT_TRUE(write_file_atomically(dir.path() / "session.json", "{\"id\": 1}").ok());
  auto bad = Session::open(dir.path());
  EXPECT_EQ(bad.error().code, ErrorCode::kParse);
  EXPECT_NE(bad.error().message.find("session.json: key"), std::string::npos);
  auto not_empty = Session::create(dir.path(), sample_info());
  EXPECT_EQ(not_empty.error().code, ErrorCode::kInvalidArgument);
  EXPECT_NE(not_empty.error().message.find("not an empty folder"), std::string::npos);
  auto no_parent = Session::create(dir.path() / "a" / "b", sample_info());
  EXPECT_EQ(no_parent.error().code, ErrorCode::kNotFound);
  SessionInfo invalid = sample_info();
  invalid.cameras[0].width = 0;
  auto rejected = Session::create(dir.path() / "new", invalid);
  EXPECT_EQ(rejected.error().code, ErrorCode::kInvalidArgument);
  EXPECT_NE(rejected.error().message.find("key 'cameras[0].width'"), std::string::npos);
  EXPECT_FALSE(fs::exists(dir.path() / "new"));
}


// Catches a recovery whose counts are not what a reader finds: a cleanly closed take log with a
// damaged record counted from its index (5 frames, 4 intact), a crashed one (no index) not
// repaired or its trigger span left out of the take's pulse count.
TEST(SessionRecovery, CountsTheIntactFramesOfEveryTakeLog) {
  TempDir dir;
  const fs::path folder = dir.path() / "take-001";
  SessionInfo info = sample_info();
  info.state = SessionState::kRecording;
  info.counts.triggers = 0;
  for (auto& [id, c] : info.counts.cameras) c = {0, 0};
  auto created = Session::create(folder, info);
  ASSERT_TRUE(created.ok()) << created.error().message;
  auto session = Session::open(folder);
  ASSERT_TRUE(session.ok()) << session.error().message;
  const auto write = [&](const std::string& cam, std::uint64_t first, int n, std::size_t bytes,
                         int damaged, bool crash) {
    auto w = session->create_log(cam, LogKind::kTake);
    ASSERT_TRUE(w.ok()) << w.error().message;
    std::uint64_t damaged_at = 0, end = 0;
    for (int i = 0; i < n; ++i) {
      FrameRecordMeta m;
      m.trigger_index = first + static_cast<std::uint64_t>(i);
      if (i == damaged) damaged_at = (*w)->bytes_written();
      std::vector<std::uint8_t> pixels(bytes);
      for (std::size_t k = 0; k < bytes; ++k) pixels[k] = static_cast<std::uint8_t>(k * 7 + i);
      ASSERT_TRUE((*w)->append(m, pixels).ok());
      end = (*w)->bytes_written();
    }
    ASSERT_TRUE((*w)->close().ok());
    const fs::path path = folder / (cam + ".frames");
    if (crash) fs::resize_file(path, end);  // the index and footer never written
    if (damaged >= 0) {
      std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
      f.seekp(static_cast<std::streamoff>(damaged_at + kFrameRecordHeaderBytes + 5));
      f.put('\x5a');
    }
  };
  write("cam1", 10, 5, 640 * 480, /*damaged=*/2, /*crash=*/false);
  write("cam2", 8, 6, 320 * 240 * 3, /*damaged=*/-1, /*crash=*/true);
  auto r = recover_session(*session);
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ(r->failures, 0);
  EXPECT_TRUE(r->changed);
  EXPECT_EQ(r->state, SessionState::kRecovered);
  ASSERT_EQ(r->logs.size(), 2u);
  EXPECT_EQ(r->logs[0].camera_id, "cam1");
  EXPECT_EQ(r->logs[0].frames, 4u);
  EXPECT_EQ(r->logs[0].bad_records, 1u);
  EXPECT_FALSE(r->logs[0].changed);
  EXPECT_TRUE(r->logs[1].changed);
  EXPECT_EQ(r->logs[1].frames, 6u);
  const SessionInfo after = read_session_json(folder / "session.json").value();
  EXPECT_EQ(after.state, SessionState::kRecovered);
  EXPECT_EQ(after.counts.cameras.at("cam1").frames, 4u);
  EXPECT_EQ(after.counts.cameras.at("cam2").frames, 6u);
  EXPECT_EQ(after.counts.triggers, 7u);  // pulses 8..14
  // A second run changes nothing.
  auto again = recover_session(*session);
  ASSERT_TRUE(again.ok());
  EXPECT_FALSE(again->changed);
  EXPECT_EQ(read_session_json(folder / "session.json").value(), after);
}

}  // namespace
}  // namespace fvv
