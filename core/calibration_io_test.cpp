#include "core/calibration_io.h"

#include <gtest/gtest.h>

#include "core/test_temp_dir.h"
#include <unistd.h>

#include <Eigen/Geometry>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>
#include <random>

#include "core/atomic_file.h"

namespace fvv {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

using fvv::testing::TempDir;

Eigen::Matrix3d random_rotation(std::mt19937& rng) {
  std::normal_distribution<double> n;
  return Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
}

// Three cameras, one per distortion model, with values that do not print short (so that a
// writer which rounds is caught).
CameraRig sample_rig() {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  CameraRig rig;
  const Distortion models[3] = {
      Distortion::opencv({-0.2650912345678901, -0.04674, 0.001833, -0.000315, 0.25232}).value(),
      Distortion::tsai(-0.0812345678901234, 1.0123456789).value(), Distortion::none()};
  for (int i = 0; i < 3; ++i) {
    auto camera =
        Camera::create(fmt::format("cam{}", i), 320 + 8 * i, 240,
                       Intrinsics{300.0 + u(rng), 301.0 + u(rng), 159.5 + u(rng), 119.5 + u(rng)},
                       models[i], random_rotation(rng),
                       Eigen::Vector3d(u(rng), u(rng), 3.0 + u(rng)))
            .value();
    EXPECT_TRUE(camera.set_color_gains({1.0 + 0.1 * u(rng), 1.0, 1.0 + 0.1 * u(rng)}).ok());
    EXPECT_TRUE(camera.set_rms_px(0.1 + 0.05 * u(rng)).ok());
    rig.cameras.push_back(std::move(camera));
  }
  return rig;
}

void expect_same_camera(const Camera& a, const Camera& b) {
  EXPECT_EQ(a.id(), b.id());
  EXPECT_EQ(a.width(), b.width());
  EXPECT_EQ(a.height(), b.height());
  EXPECT_EQ(a.K(), b.K());
  EXPECT_EQ(a.distortion(), b.distortion());
  EXPECT_EQ(a.rotation(), b.rotation());
  EXPECT_EQ(a.translation(), b.translation());
  EXPECT_EQ(a.color_gains(), b.color_gains());
  EXPECT_EQ(a.rms_px(), b.rms_px());
}

// The example of ARCHITECTURE.md with numbers filled in: the contract other parts write.
constexpr const char* kArchitectureExample = R"({ "world": {"units": "m", "up": "+z"},
  "cameras": [ { "id": "cam0", "width": 320, "height": 240,
                 "K": [[300, 0, 160], [0, 300, 120], [0, 0, 1]],
                 "distortion": {"model": "opencv", "coeffs": [-0.1, 0.01, 0, 0, 0]},
                 "R": [[1, 0, 0], [0, 0, -1], [0, 1, 0]], "t": [0, 1.5, 4],
                 "color_gains": [1.02, 1, 0.97], "rms_px": 0.12 },
               { "id": "cam1", "width": 320, "height": 240,
                 "K": [[300, 0, 160], [0, 300, 120], [0, 0, 1]],
                 "distortion": {"model": "tsai", "kappa1": -0.05, "sx": 1.01},
                 "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0, 0, 0],
                 "color_gains": [1, 1, 1], "rms_px": 0 } ] })";

// Catches: a reader that does not accept the exact schema of ARCHITECTURE.md or reads the values
// into the wrong places (row/column order of K and R, coefficient order).
TEST(CalibrationIo, ReadsTheArchitectureExample) {
  auto rig = parse_calibration(kArchitectureExample, "calibration.json");
  ASSERT_TRUE(rig.ok()) << rig.error().message;
  ASSERT_EQ(rig->cameras.size(), 2u);
  const Camera& c = *rig->get("cam0").value();
  EXPECT_EQ(c.intrinsics().cx, 160.0);
  EXPECT_EQ(c.distortion().model(), DistortionModel::kOpenCv);
  EXPECT_EQ(c.distortion().opencv_coeffs()[1], 0.01);
  EXPECT_EQ(c.rotation()(1, 2), -1.0);
  EXPECT_EQ(c.translation().y(), 1.5);
  EXPECT_EQ(c.color_gains().x(), 1.02);
  EXPECT_EQ(c.rms_px(), 0.12);
  // R maps world +Z (up) to camera -y (up in the image): this camera looks along world +Y.
  EXPECT_NEAR((c.optical_axis() - Eigen::Vector3d(0, 1, 0)).norm(), 0.0, 1e-15);
  const Camera& tsai = *rig->find("cam1");
  EXPECT_EQ(tsai.distortion().kappa1(), -0.05);
  EXPECT_EQ(tsai.distortion().sx(), 1.01);
  EXPECT_EQ(rig->find("cam9"), nullptr);
  auto missing = rig->get("cam9");
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.error().message.find("cameras: cam0, cam1"), std::string::npos);
}

// Catches: a writer that loses precision (a re-read calibration must project bit-identically),
// drops a key, or writes something its own reader rejects; and a non-atomic write leaving the
// temporary file behind.
TEST(CalibrationIo, WriteThenReadIsBitExact) {
  TempDir dir;
  const CameraRig rig = sample_rig();
  const fs::path path = dir.path() / "calibration.json";
  ASSERT_TRUE(write_calibration(rig, path).ok());
  auto back = read_calibration(path);
  ASSERT_TRUE(back.ok()) << back.error().message;
  ASSERT_EQ(back->cameras.size(), rig.cameras.size());
  for (std::size_t i = 0; i < rig.cameras.size(); ++i) {
    expect_same_camera(back->cameras[i], rig.cameras[i]);
  }
  // Overwrite in place; only calibration.json is left in the folder.
  ASSERT_TRUE(write_calibration(*back, path).ok());
  int files = 0;
  for (const auto& entry : fs::directory_iterator(dir.path())) {
    ++files;
    EXPECT_EQ(entry.path().filename(), "calibration.json");
  }
  EXPECT_EQ(files, 1);
  // The text is plain JSON that any reader accepts.
  std::ifstream in(path);
  const json doc = json::parse(in);
  EXPECT_EQ(doc["cameras"][1]["distortion"]["model"], "tsai");
  EXPECT_EQ(doc["world"]["up"], "+z");
}

// Catches: write errors reported as success or as a crash.
TEST(CalibrationIo, WriteErrorsAreValues) {
  const CameraRig rig = sample_rig();
  auto s = write_calibration(rig, "/nonexistent-folder-fvv/calibration.json");
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().code, ErrorCode::kNotFound);
  EXPECT_NE(s.error().message.find("/nonexistent-folder-fvv/calibration.json"), std::string::npos);
  CameraRig duplicate = rig;
  duplicate.cameras.push_back(rig.cameras[0]);
  s = write_calibration(duplicate, "/tmp/never-written.json");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.error().message.find("'cam0' appears more than once"), std::string::npos);
  EXPECT_FALSE(fs::exists("/tmp/never-written.json"));
  EXPECT_EQ(read_calibration("/nonexistent-folder-fvv/c.json").error().code, ErrorCode::kNotFound);
}

struct BadCase {
  const char* name;
  std::function<void(json&)> mutate;
  std::vector<std::string> expected;  // substrings of the message
};

// Catches: malformed calibrations accepted (they would silently corrupt every later stage) and
// errors that do not name the file, the camera and the key.
TEST(CalibrationIo, RejectsMalformedFilesNamingFileCameraAndKey) {
  const json good = json::parse(kArchitectureExample);
  const std::vector<BadCase> cases = {
      {"missing K",
       [](json& d) { d["cameras"][0].erase("K"); },
       {"calib.json: camera 'cam0' (cameras[0]): missing key 'K'"}},
      {"R not orthonormal",
       [](json& d) { d["cameras"][1]["R"][0][0] = 1.1; },
       {"camera 'cam1' (cameras[1])", "key 'R'", "not orthonormal"}},
      {"R reflection",
       [](json& d) { d["cameras"][1]["R"][2][2] = -1; },
       {"camera 'cam1'", "key 'R'", "reflection"}},
      {"R wrong size",
       [](json& d) { d["cameras"][0]["R"].erase(2); },
       {"camera 'cam0'", "key 'R'", "3x3", "an array of 2"}},
      {"K row wrong size",
       [](json& d) {
         d["cameras"][0]["K"][1] = json::array({300, 120});
       },
       {"key 'K'", "row 1 is an array of 2"}},
      {"K skew", [](json& d) { d["cameras"][0]["K"][0][1] = 0.3; }, {"key 'K'", "skew"}},
      {"K string",
       [](json& d) { d["cameras"][0]["K"][0][2] = "160"; },
       {"key 'K[0][2]'", "expected a number, got the string \"160\""}},
      {"t wrong size",
       [](json& d) {
         d["cameras"][0]["t"] = json::array({0, 1});
       },
       {"key 't'", "array of 3 numbers"}},
      {"coeffs wrong size",
       [](json& d) { d["cameras"][0]["distortion"]["coeffs"].erase(4); },
       {"key 'distortion.coeffs'", "5 numbers"}},
      {"unknown model",
       [](json& d) {
         d["cameras"][0]["distortion"] = {{"model", "fisheye"}};
       },
       {"key 'distortion.model'", "fisheye"}},
      {"tsai sx zero",
       [](json& d) { d["cameras"][1]["distortion"]["sx"] = 0; },
       {"camera 'cam1'", "key 'distortion.sx'"}},
      {"tsai missing kappa1",
       [](json& d) { d["cameras"][1]["distortion"].erase("kappa1"); },
       {"camera 'cam1'", "missing key 'distortion.kappa1'"}},
      {"opencv key on tsai",
       [](json& d) { d["cameras"][1]["distortion"]["coeffs"] = {0}; },
       {"camera 'cam1'", "unknown key 'distortion.coeffs'"}},
      {"typo key",
       [](json& d) {
         d["cameras"][0]["color_gain"] = {1, 1, 1};
       },
       {"camera 'cam0'", "unknown key 'color_gain'"}},
      {"fractional width",
       [](json& d) { d["cameras"][0]["width"] = 320.5; },
       {"key 'width'", "integer"}},
      {"zero height", [](json& d) { d["cameras"][0]["height"] = 0; }, {"key 'height'"}},
      {"bad id",
       [](json& d) { d["cameras"][1]["id"] = "../cam1"; },
       {"cameras[1]: key 'id'", "'../cam1'"}},
      {"duplicate id",
       [](json& d) { d["cameras"][1]["id"] = "cam0"; },
       {"cameras[1]", "already used"}},
      {"negative gain",
       [](json& d) { d["cameras"][0]["color_gains"][2] = -1; },
       {"key 'color_gains'"}},
      {"negative rms", [](json& d) { d["cameras"][0]["rms_px"] = -0.5; }, {"key 'rms_px'"}},
      {"units mm", [](json& d) { d["world"]["units"] = "mm"; }, {"key 'world.units'", "metres"}},
      {"y up", [](json& d) { d["world"]["up"] = "+y"; }, {"key 'world.up'"}},
      {"no cameras", [](json& d) { d["cameras"] = json::array(); }, {"key 'cameras'"}},
      {"camera not object", [](json& d) { d["cameras"][0] = 5; }, {"cameras[0]", "object"}},
  };
  for (const BadCase& c : cases) {
    json doc = good;
    c.mutate(doc);
    auto rig = parse_calibration(doc.dump(), "calib.json");
    ASSERT_FALSE(rig.ok()) << c.name;
    EXPECT_EQ(rig.error().code, ErrorCode::kParse) << c.name;
    EXPECT_EQ(rig.error().message.rfind("calib.json: ", 0), 0u) << rig.error().message;
    for (const std::string& s : c.expected) {
      EXPECT_NE(rig.error().message.find(s), std::string::npos)
          << c.name << ": '" << s << "' not in: " << rig.error().message;
    }
  }
}

// Catches: JSON syntax errors without a position, and garbage input crashing the reader.
TEST(CalibrationIo, SyntaxErrorsNameLineAndColumn) {
  auto rig = parse_calibration("{\n  \"world\": {\"units\": \"m\",\n  }\n}", "bad.json");
  ASSERT_FALSE(rig.ok());
  EXPECT_EQ(rig.error().message.rfind("bad.json:3:3: not valid JSON", 0), 0u)
      << rig.error().message;
  for (std::string_view garbage : {"", "[]", "null", "{\"cameras\": 1e999}", "\xff\xfe"}) {
    auto r = parse_calibration(garbage, "g.json");
    EXPECT_FALSE(r.ok()) << garbage;
  }
}

// Catches: an OpenCV YAML export that OpenCV cannot read, or whose matrices disagree with the
// camera (R transposed, t in the wrong unit, coefficients reordered): the read-back values must
// make cv::projectPoints agree with Camera::project.
TEST(CalibrationIo, OpenCvYamlExportReadsBackWithCvFileStorage) {
  TempDir dir;
  const CameraRig rig = sample_rig();
  const fs::path path = dir.path() / "rig.yml";
  ASSERT_TRUE(export_opencv_yaml(rig, path).ok());
  cv::FileStorage in(path.string(), cv::FileStorage::READ);
  ASSERT_TRUE(in.isOpened());
  EXPECT_EQ(static_cast<std::string>(in["world_units"]), "m");
  EXPECT_EQ(static_cast<std::string>(in["world_up"]), "+z");
  EXPECT_EQ(static_cast<int>(in["camera_count"]), 3);
  const cv::FileNode cameras = in["cameras"];
  ASSERT_TRUE(cameras.isSeq());
  ASSERT_EQ(cameras.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    const Camera& c = rig.cameras[i];
    const cv::FileNode node = cameras[static_cast<int>(i)];
    EXPECT_EQ(static_cast<std::string>(node["id"]), c.id());
    EXPECT_EQ(static_cast<int>(node["image_width"]), c.width());
    EXPECT_EQ(static_cast<int>(node["image_height"]), c.height());
    cv::Mat k, r, t, d, rvec, gains;
    node["camera_matrix"] >> k;
    node["R"] >> r;
    node["t"] >> t;
    node["rvec"] >> rvec;
    node["color_gains"] >> gains;
    Eigen::Matrix3d k_e, r_e;
    cv::cv2eigen(k, k_e);
    cv::cv2eigen(r, r_e);
    EXPECT_EQ(k_e, c.K());
    EXPECT_EQ(r_e, c.rotation());
    EXPECT_EQ(t.at<double>(2), c.translation().z());
    EXPECT_EQ(gains.at<double>(0), c.color_gains().x());
    EXPECT_EQ(static_cast<double>(node["rms_px"]), c.rms_px());
    EXPECT_EQ(static_cast<std::string>(node["distortion_model"]),
              std::string(to_string(c.distortion().model())));
    if (c.distortion().model() == DistortionModel::kTsai) {
      EXPECT_TRUE(node["distortion_coefficients"].empty());
      EXPECT_EQ(static_cast<double>(node["tsai_kappa1"]), c.distortion().kappa1());
      EXPECT_EQ(static_cast<double>(node["tsai_sx"]), c.distortion().sx());
      continue;
    }
    node["distortion_coefficients"] >> d;
    ASSERT_EQ(d.total(), 5u);
    const std::vector<cv::Point3d> points = {{0.1, 0.2, 0.3}, {-0.3, 0.1, -0.2}, {0, 0, 0}};
    std::vector<cv::Point2d> projected;
    cv::projectPoints(points, rvec, t, k, d, projected);
    for (std::size_t j = 0; j < points.size(); ++j) {
      const auto ours = c.project({points[j].x, points[j].y, points[j].z});
      ASSERT_TRUE(ours.has_value());
      EXPECT_NEAR(ours->x(), projected[j].x, 1e-6);
      EXPECT_NEAR(ours->y(), projected[j].y, 1e-6);
    }
  }
}

// Catches: read_file trusting a wrong path to a huge file or a folder.
TEST(CalibrationIo, ReadFileRejectsFoldersAndHugeFiles) {
  TempDir dir;
  EXPECT_FALSE(read_file(dir.path()).ok());
  ASSERT_TRUE(write_file_atomically(dir.path() / "big", std::string(1000, 'x')).ok());
  auto r = read_file(dir.path() / "big", 999);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().code, ErrorCode::kOutOfRange);
  EXPECT_EQ(read_file(dir.path() / "big").value().size(), 1000u);
}

}  // namespace
}  // namespace fvv

namespace fvv {
namespace {

// Catches: a crash or exception escaping on malformed calibration files: random byte edits of a
// valid file must each give a rig or an error.
TEST(CalibrationIo, RandomlyCorruptedFilesNeverCrash) {
  std::mt19937 rng(13);
  const std::string good = format_calibration(sample_rig());
  const char alphabet[] = "{}[],:\"0123456789.-+eE nulltrue\\\x01\xff";
  std::uniform_int_distribution<std::size_t> pick(0, sizeof alphabet - 2);
  int errors = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    std::string text = good;
    for (int edit = 0; edit < 1 + trial % 3; ++edit) {
      const std::size_t at = rng() % text.size();
      switch (rng() % 3) {
        case 0:
          text[at] = alphabet[pick(rng)];
          break;
        case 1:
          text.erase(at, 1 + rng() % 6);
          break;
        default:
          text.insert(at, 1, alphabet[pick(rng)]);
          break;
      }
    }
    errors += parse_calibration(text, "c.json").ok() ? 0 : 1;
  }
  EXPECT_GT(errors, 1500);
}

}  // namespace
}  // namespace fvv
