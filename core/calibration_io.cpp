#include "core/calibration_io.h"

#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>
#include <set>

#include "core/atomic_file.h"
#include "core/json_util.h"
#include "core/identifier.h"

namespace fvv {

// ---- CameraRig -----------------------------------------------------------------------------

const Camera* CameraRig::find(std::string_view id) const {
  for (const Camera& c : cameras) {
    if (c.id() == id) return &c;
  }
  return nullptr;
}

Camera* CameraRig::find(std::string_view id) {
  for (Camera& c : cameras) {
    if (c.id() == id) return &c;
  }
  return nullptr;
}

Result<const Camera*> CameraRig::get(std::string_view id) const {
  if (const Camera* c = find(id)) return c;
  std::string ids;
  for (const Camera& c : cameras) ids += (ids.empty() ? "" : ", ") + c.id();
  return make_error(ErrorCode::kNotFound, "no camera '{}' in the rig (cameras: {})", id,
                    ids.empty() ? "none" : ids);
}

Status CameraRig::check() const {
  if (cameras.empty()) return make_error(ErrorCode::kInvalidArgument, "the rig has no cameras");
  std::set<std::string_view> seen;
  for (const Camera& c : cameras) {
    if (!seen.insert(c.id()).second) {
      return make_error(ErrorCode::kInvalidArgument, "camera id '{}' appears more than once",
                        c.id());
    }
  }
  return {};
}

// ---- Reading -------------------------------------------------------------------------------

namespace {

using nlohmann::json;


// Where a value is: "file: camera 'cam0' (cameras[0])" and the key under it.
struct Where {
  std::string prefix;
  Error error(std::string_view key, std::string_view what) const {
    return make_error(ErrorCode::kParse, "{}: key '{}': {}", prefix, key, what);
  }
};

Status check_keys(const json& object, std::initializer_list<std::string_view> allowed,
                  const Where& where, std::string_view parent) {
  for (const auto& item : object.items()) {
    bool known = false;
    for (std::string_view a : allowed) known = known || item.key() == a;
    if (!known) {
      std::string list;
      for (std::string_view a : allowed) list += fmt::format("{}'{}'", list.empty() ? "" : ", ", a);
      const std::string key =
          parent.empty() ? item.key() : fmt::format("{}.{}", parent, item.key());
      return make_error(ErrorCode::kParse, "{}: unknown key '{}' (expected only {})", where.prefix,
                        key, list);
    }
  }
  return {};
}

Result<const json*> member(const json& object, std::string_view key, const Where& where,
                           std::string_view shown_key = {}) {
  const auto it = object.find(key);
  if (it == object.end()) {
    return make_error(ErrorCode::kParse, "{}: missing key '{}'", where.prefix,
                      shown_key.empty() ? key : shown_key);
  }
  return &*it;
}

Result<double> number(const json& v, const Where& where, std::string_view key) {
  if (!v.is_number()) return where.error(key, "expected a number, got " + describe_json_value(v));
  const double d = v.get<double>();
  if (!std::isfinite(d)) return where.error(key, "number is out of range: " + v.dump());
  return d;
}

Result<int> image_size(const json& v, const Where& where, std::string_view key) {
  if (!v.is_number_integer() || v.get<std::int64_t>() < 1 || v.get<std::int64_t>() > 65535) {
    return where.error(key, "expected an integer 1..65535 (pixels), got " + describe_json_value(v));
  }
  return static_cast<int>(v.get<std::int64_t>());
}

template <int N>
Result<Eigen::Matrix<double, N, 1>> vector_of(const json& v, const Where& where,
                                              std::string_view key) {
  if (!v.is_array() || v.size() != N) {
    return where.error(key,
                       fmt::format("expected an array of {} numbers, got {}", N, describe_json_value(v)));
  }
  Eigen::Matrix<double, N, 1> out;
  for (int i = 0; i < N; ++i) {
    FVV_ASSIGN_OR_RETURN(out(i), number(v[i], where, fmt::format("{}[{}]", key, i)));
  }
  return out;
}

Result<Eigen::Matrix3d> matrix3(const json& v, const Where& where, std::string_view key) {
  const char* shape = "expected a 3x3 array of numbers (3 rows of 3)";
  if (!v.is_array() || v.size() != 3) {
    return where.error(key, fmt::format("{}, got {}", shape, describe_json_value(v)));
  }
  Eigen::Matrix3d m;
  for (int r = 0; r < 3; ++r) {
    if (!v[r].is_array() || v[r].size() != 3) {
      return where.error(key, fmt::format("{}, row {} is {}", shape, r, describe_json_value(v[r])));
    }
    for (int c = 0; c < 3; ++c) {
      FVV_ASSIGN_OR_RETURN(m(r, c), number(v[r][c], where, fmt::format("{}[{}][{}]", key, r, c)));
    }
  }
  return m;
}

Result<Distortion> read_distortion(const json& v, const Where& where) {
  if (!v.is_object()) return where.error("distortion", "expected an object, got " + describe_json_value(v));
  FVV_ASSIGN_OR_RETURN(const json* model_value, member(v, "model", where, "distortion.model"));
  if (!model_value->is_string()) {
    return where.error("distortion.model",
                       "expected \"none\", \"opencv\" or \"tsai\", got " + describe_json_value(*model_value));
  }
  auto model = parse_distortion_model(model_value->get<std::string>());
  if (!model.ok()) return where.error("distortion.model", model.error().message);
  switch (*model) {
    case DistortionModel::kNone:
      FVV_TRY(check_keys(v, {"model"}, where, "distortion"));
      return Distortion::none();
    case DistortionModel::kOpenCv: {
      FVV_TRY(check_keys(v, {"model", "coeffs"}, where, "distortion"));
      FVV_ASSIGN_OR_RETURN(const json* coeffs, member(v, "coeffs", where, "distortion.coeffs"));
      if (!coeffs->is_array() || coeffs->size() != 5) {
        return where.error(
            "distortion.coeffs",
            "expected an array of 5 numbers [k1, k2, p1, p2, k3], got " + describe_json_value(*coeffs));
      }
      std::array<double, 5> c{};
      for (int i = 0; i < 5; ++i) {
        FVV_ASSIGN_OR_RETURN(c[i],
                             number((*coeffs)[i], where, fmt::format("distortion.coeffs[{}]", i)));
      }
      auto d = Distortion::opencv(c);
      if (!d.ok()) return where.error("distortion.coeffs", d.error().message);
      return d;
    }
    case DistortionModel::kTsai: {
      FVV_TRY(check_keys(v, {"model", "kappa1", "sx"}, where, "distortion"));
      FVV_ASSIGN_OR_RETURN(const json* k, member(v, "kappa1", where, "distortion.kappa1"));
      FVV_ASSIGN_OR_RETURN(const double kappa1, number(*k, where, "distortion.kappa1"));
      FVV_ASSIGN_OR_RETURN(const json* s, member(v, "sx", where, "distortion.sx"));
      FVV_ASSIGN_OR_RETURN(const double sx, number(*s, where, "distortion.sx"));
      auto d = Distortion::tsai(kappa1, sx);
      if (!d.ok()) return where.error("distortion.sx", d.error().message);
      return d;
    }
  }
  return where.error("distortion.model", "unhandled model");
}

Result<Camera> read_camera(const json& v, std::size_t index, std::string_view source) {
  Where where{fmt::format("{}: cameras[{}]", source, index)};
  if (!v.is_object()) {
    return make_error(ErrorCode::kParse, "{}: expected an object, got {}", where.prefix,
                      describe_json_value(v));
  }
  FVV_ASSIGN_OR_RETURN(const json* id_value, member(v, "id", where));
  if (!id_value->is_string())
    return where.error("id", "expected a string, got " + describe_json_value(*id_value));
  const std::string id = id_value->get<std::string>();
  if (auto s = check_identifier("camera id", id); !s.ok()) {
    return where.error("id", s.error().message);
  }
  where.prefix = fmt::format("{}: camera '{}' (cameras[{}])", source, id, index);
  FVV_TRY(
      check_keys(v, {"id", "width", "height", "K", "distortion", "R", "t", "color_gains", "rms_px"},
                 where, ""));

  FVV_ASSIGN_OR_RETURN(const json* w, member(v, "width", where));
  FVV_ASSIGN_OR_RETURN(const int width, image_size(*w, where, "width"));
  FVV_ASSIGN_OR_RETURN(const json* h, member(v, "height", where));
  FVV_ASSIGN_OR_RETURN(const int height, image_size(*h, where, "height"));

  FVV_ASSIGN_OR_RETURN(const json* k_value, member(v, "K", where));
  FVV_ASSIGN_OR_RETURN(const Eigen::Matrix3d k, matrix3(*k_value, where, "K"));
  auto intrinsics = Intrinsics::from_matrix(k);
  if (!intrinsics.ok()) return where.error("K", intrinsics.error().message);

  FVV_ASSIGN_OR_RETURN(const json* d_value, member(v, "distortion", where));
  FVV_ASSIGN_OR_RETURN(const Distortion distortion, read_distortion(*d_value, where));

  FVV_ASSIGN_OR_RETURN(const json* r_value, member(v, "R", where));
  FVV_ASSIGN_OR_RETURN(const Eigen::Matrix3d r, matrix3(*r_value, where, "R"));
  FVV_ASSIGN_OR_RETURN(const json* t_value, member(v, "t", where));
  FVV_ASSIGN_OR_RETURN(const Eigen::Vector3d t, vector_of<3>(*t_value, where, "t"));

  FVV_ASSIGN_OR_RETURN(const json* g_value, member(v, "color_gains", where));
  FVV_ASSIGN_OR_RETURN(const Eigen::Vector3d gains, vector_of<3>(*g_value, where, "color_gains"));
  FVV_ASSIGN_OR_RETURN(const json* rms_value, member(v, "rms_px", where));
  FVV_ASSIGN_OR_RETURN(const double rms_px, number(*rms_value, where, "rms_px"));

  auto camera = Camera::create(id, width, height, *intrinsics, distortion, r, t);
  if (!camera.ok()) {
    // Id, size, K and finiteness were checked above: what Camera::create can still reject is R
    // (not orthonormal, or a reflection). Its message starts with "camera 'id': ".
    std::string message = camera.error().message;
    const std::string lead = fmt::format("camera '{}': ", id);
    if (message.rfind(lead, 0) == 0) message = message.substr(lead.size());
    return where.error("R", message);
  }
  if (auto s = camera->set_color_gains(gains); !s.ok()) {
    return where.error("color_gains", "expected 3 positive numbers (r, g, b multipliers)");
  }
  if (auto s = camera->set_rms_px(rms_px); !s.ok()) {
    return where.error("rms_px", fmt::format("expected a number >= 0 (pixels), got {}", rms_px));
  }
  return camera;
}

// nlohmann's messages look like "[json.exception.parse_error.101] parse error at line 3, column
// 14: syntax error while parsing ...": keep only the part after the position, which we print in
// the compiler's file:line:column form.
std::string describe_parse_error(std::string_view text, const json::parse_error& e,
                                 std::string_view source) {
  const std::size_t byte = std::min<std::size_t>(e.byte == 0 ? 0 : e.byte - 1, text.size());
  std::size_t line = 1, column = 1;
  for (std::size_t i = 0; i < byte; ++i) {
    if (text[i] == '\n') {
      ++line;
      column = 1;
    } else {
      ++column;
    }
  }
  std::string what = e.what();
  if (const auto colon = what.find(": ", what.find("parse error")); colon != std::string::npos) {
    what = what.substr(colon + 2);
  }
  return fmt::format("{}:{}:{}: not valid JSON: {}", source, line, column, what);
}

}  // namespace

Result<CameraRig> parse_calibration(std::string_view json_text, std::string_view source_name) {
  json doc;
  try {
    doc = json::parse(json_text.begin(), json_text.end());
  } catch (const json::parse_error& e) {
    return make_error(ErrorCode::kParse, "{}", describe_parse_error(json_text, e, source_name));
  } catch (const json::exception& e) {
    // e.g. out_of_range.406 "number overflow parsing '1e999'", which has no position.
    std::string what = e.what();
    if (const auto bracket = what.find("] "); bracket != std::string::npos) {
      what = what.substr(bracket + 2);
    }
    return make_error(ErrorCode::kParse, "{}: not valid JSON: {}", source_name, what);
  }
  const Where top{std::string(source_name)};
  if (!doc.is_object()) {
    return make_error(ErrorCode::kParse, "{}: expected a JSON object at the top, got {}",
                      source_name, describe_json_value(doc));
  }
  FVV_TRY(check_keys(doc, {"world", "cameras"}, top, ""));
  FVV_ASSIGN_OR_RETURN(const json* world, member(doc, "world", top));
  if (!world->is_object()) {
    return top.error("world",
                     "expected {\"units\": \"m\", \"up\": \"+z\"}, got " + describe_json_value(*world));
  }
  FVV_TRY(check_keys(*world, {"units", "up"}, top, "world"));
  FVV_ASSIGN_OR_RETURN(const json* units, member(*world, "units", top, "world.units"));
  if (*units != "m") {
    return top.error("world.units",
                     "fvv's world frame is in metres: expected \"m\", got " + describe_json_value(*units));
  }
  FVV_ASSIGN_OR_RETURN(const json* up, member(*world, "up", top, "world.up"));
  if (*up != "+z") {
    return top.error("world.up",
                     "fvv's world frame has +Z up: expected \"+z\", got " + describe_json_value(*up));
  }
  FVV_ASSIGN_OR_RETURN(const json* cameras, member(doc, "cameras", top));
  if (!cameras->is_array() || cameras->empty()) {
    return top.error("cameras",
                     "expected a non-empty array of cameras, got " + describe_json_value(*cameras));
  }
  CameraRig rig;
  rig.cameras.reserve(cameras->size());
  for (std::size_t i = 0; i < cameras->size(); ++i) {
    FVV_ASSIGN_OR_RETURN(Camera camera, read_camera((*cameras)[i], i, source_name));
    if (rig.find(camera.id())) {
      return make_error(ErrorCode::kParse,
                        "{}: camera '{}' (cameras[{}]): key 'id': '{}' is "
                        "already used by an earlier camera; camera ids must be unique",
                        source_name, camera.id(), i, camera.id());
    }
    rig.cameras.push_back(std::move(camera));
  }
  return rig;
}

Result<CameraRig> read_calibration(const std::filesystem::path& path) {
  FVV_ASSIGN_OR_RETURN(const std::string text, read_file(path));
  return parse_calibration(text, path.string());
}

// ---- Writing -------------------------------------------------------------------------------

namespace {

// Shortest text that reads back to the same double (fmt's default for doubles).
std::string num(double v) { return fmt::format("{}", v); }

std::string row3(double a, double b, double c) {
  return fmt::format("[{}, {}, {}]", num(a), num(b), num(c));
}

std::string matrix_text(const Eigen::Matrix3d& m) {
  return fmt::format("[{}, {}, {}]", row3(m(0, 0), m(0, 1), m(0, 2)),
                     row3(m(1, 0), m(1, 1), m(1, 2)), row3(m(2, 0), m(2, 1), m(2, 2)));
}

std::string distortion_text(const Distortion& d) {
  switch (d.model()) {
    case DistortionModel::kNone:
      return R"({"model": "none"})";
    case DistortionModel::kOpenCv: {
      const auto& c = d.opencv_coeffs();
      return fmt::format(R"({{"model": "opencv", "coeffs": [{}, {}, {}, {}, {}]}})", num(c[0]),
                         num(c[1]), num(c[2]), num(c[3]), num(c[4]));
    }
    case DistortionModel::kTsai:
      return fmt::format(R"({{"model": "tsai", "kappa1": {}, "sx": {}}})", num(d.kappa1()),
                         num(d.sx()));
  }
  return R"({"model": "none"})";
}

}  // namespace

std::string format_calibration(const CameraRig& rig) {
  FVV_CHECK(rig.check().ok());
  std::string out = "{\n  \"world\": {\"units\": \"m\", \"up\": \"+z\"},\n  \"cameras\": [\n";
  for (std::size_t i = 0; i < rig.cameras.size(); ++i) {
    const Camera& c = rig.cameras[i];
    const Eigen::Vector3d& t = c.translation();
    const Eigen::Vector3d& g = c.color_gains();
    out += "    {\n";
    out += fmt::format("      \"id\": {},\n", json(c.id()).dump());
    out += fmt::format("      \"width\": {},\n      \"height\": {},\n", c.width(), c.height());
    out += fmt::format("      \"K\": {},\n", matrix_text(c.K()));
    out += fmt::format("      \"distortion\": {},\n", distortion_text(c.distortion()));
    out += fmt::format("      \"R\": {},\n", matrix_text(c.rotation()));
    out += fmt::format("      \"t\": {},\n", row3(t.x(), t.y(), t.z()));
    out += fmt::format("      \"color_gains\": {},\n", row3(g.x(), g.y(), g.z()));
    out += fmt::format("      \"rms_px\": {}\n", num(c.rms_px()));
    out += i + 1 < rig.cameras.size() ? "    },\n" : "    }\n";
  }
  out += "  ]\n}\n";
  return out;
}

Status write_calibration(const CameraRig& rig, const std::filesystem::path& path) {
  if (auto s = rig.check(); !s.ok()) return s.error().with_context(path.string());
  return write_file_atomically(path, format_calibration(rig));
}

Status export_opencv_yaml(const CameraRig& rig, const std::filesystem::path& path) {
  if (auto s = rig.check(); !s.ok()) return s.error().with_context(path.string());
  std::string text;
  try {
    cv::FileStorage fs(
        ".yml", cv::FileStorage::WRITE | cv::FileStorage::MEMORY | cv::FileStorage::FORMAT_YAML);
    fs << "world_units"
       << "m";
    fs << "world_up"
       << "+z";
    fs << "camera_count" << static_cast<int>(rig.cameras.size());
    fs << "cameras"
       << "[";
    for (const Camera& c : rig.cameras) {
      cv::Mat k, r, rvec;
      cv::eigen2cv(c.K(), k);
      cv::eigen2cv(c.rotation(), r);
      cv::Rodrigues(r, rvec);
      const cv::Mat t =
          (cv::Mat_<double>(3, 1) << c.translation().x(), c.translation().y(), c.translation().z());
      const cv::Mat gains =
          (cv::Mat_<double>(1, 3) << c.color_gains().x(), c.color_gains().y(), c.color_gains().z());
      fs << "{";
      fs << "id" << c.id();
      fs << "image_width" << c.width() << "image_height" << c.height();
      fs << "camera_matrix" << k;
      fs << "distortion_model" << std::string(to_string(c.distortion().model()));
      if (c.distortion().model() == DistortionModel::kTsai) {
        fs << "tsai_kappa1" << c.distortion().kappa1() << "tsai_sx" << c.distortion().sx();
      } else {
        const auto& d = c.distortion().opencv_coeffs();
        fs << "distortion_coefficients" << (cv::Mat_<double>(1, 5) << d[0], d[1], d[2], d[3], d[4]);
      }
      fs << "R" << r << "t" << t << "rvec" << rvec;
      fs << "color_gains" << gains << "rms_px" << c.rms_px();
      fs << "}";
    }
    fs << "]";
    text = fs.releaseAndGetString();
  } catch (const cv::Exception& e) {
    return make_error(ErrorCode::kInternal, "{}: OpenCV could not write the YAML: {}",
                      path.string(), e.what());
  }
  return write_file_atomically(path, text);
}

Status check_log_size(const FrameLogReader& log, const Camera& camera) {
  const FrameLogHeader& h = log.header();
  if (static_cast<int>(h.width) != camera.width() || static_cast<int>(h.height) != camera.height()) {
    return make_error(ErrorCode::kInvalidArgument,
                      "camera '{}': calibration.json gives {}x{} pixels but {} holds {}x{} frames "
                      "(a calibration of another rig or resolution: run `fvv calibrate rig`)",
                      camera.id(), camera.width(), camera.height(), log.path().string(), h.width,
                      h.height);
  }
  return {};
}

}  // namespace fvv
