#include "core/fv_package.h"

#include <cmath>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/frame_log.h"

namespace fvv {
namespace {

using json = nlohmann::json;

json shape_to_json(const body::Shape& s) {
  return {{"bone_scale", s.bone_scale}, {"bezier", s.bezier}};
}

Result<body::Shape> shape_from_json(const json& j, const std::string& where) {
  body::Shape s;
  try {
    const auto bone = j.at("bone_scale").get<std::vector<double>>();
    const auto bez = j.at("bezier").get<std::vector<std::vector<std::vector<double>>>>();
    if (bone.size() != s.bone_scale.size() || bez.size() != s.bezier.size()) {
      return make_error(ErrorCode::kParse, "{}: shape needs {} segments", where, s.bone_scale.size());
    }
    for (std::size_t i = 0; i < bone.size(); ++i) {
      if (!(bone[i] > 0.2 && bone[i] < 5)) {
        return make_error(ErrorCode::kParse, "{}: bone_scale[{}] = {} is outside (0.2, 5)", where, i,
                          bone[i]);
      }
      s.bone_scale[i] = bone[i];
      if (bez[i].size() != 2) return make_error(ErrorCode::kParse, "{}: bezier[{}] needs 2 axes", where, i);
      for (int a = 0; a < 2; ++a) {
        if (bez[i][a].size() != 4) {
          return make_error(ErrorCode::kParse, "{}: bezier[{}][{}] needs 4 control values", where, i, a);
        }
        for (int k = 0; k < 4; ++k) {
          const double v = bez[i][a][k];
          if (!(v > 0.1 && v < 5)) {
            return make_error(ErrorCode::kParse, "{}: bezier[{}][{}][{}] = {} is outside (0.1, 5)",
                              where, i, a, k, v);
          }
          s.bezier[i][a][k] = v;
        }
      }
    }
  } catch (const json::exception& e) {
    return make_error(ErrorCode::kParse, "{}: bad shape: {}", where, e.what());
  }
  return s;
}

Result<json> read_json(const std::filesystem::path& path, std::string_view hint) {
  std::ifstream in(path);
  if (!in) return make_error(ErrorCode::kNotFound, "{}: not found{}", path.string(), hint);
  std::stringstream ss;
  ss << in.rdbuf();
  json j = json::parse(ss.str(), nullptr, false);
  if (j.is_discarded() || !j.is_object()) {
    return make_error(ErrorCode::kParse, "{}: not a JSON object", path.string());
  }
  return j;
}

}  // namespace

body::BodyModel FvPackage::model() const {
  body::BodyModel m = body::BodyModel::generic({model_resolution});
  m.set_shape(shape);
  return m;
}

Status write_fv_package(const FvPackage& p, const std::filesystem::path& folder) {
  json j;
  j["version"] = FvPackage::kVersion;
  j["session"] = p.session;
  j["fps"] = p.fps;
  j["weighting"] = p.weighting;
  j["alpha"] = p.alpha;
  j["model"] = {{"generic_resolution", p.model_resolution}, {"vertices", p.vertices},
                {"shape", shape_to_json(p.shape)}};
  j["cameras"] = p.cameras;
  j["bytes_per_frame"] = {{"weights", p.weight_bytes_per_frame},
                          {"textures", p.texture_bytes_per_frame},
                          {"raw_cameras", p.raw_bytes_per_frame}};
  json frames = json::array();
  for (const auto& f : p.frames) {
    frames.push_back({{"frame", f.frame}, {"trigger", f.trigger}, {"time_s", f.time_s},
                      {"params", f.params}});
  }
  j["frames"] = frames;
  return write_file_atomically(folder / "package.json", j.dump(1) + "\n");
}

Result<FvPackage> read_fv_package(const std::filesystem::path& folder) {
  const auto path = folder / "package.json";
  auto j = read_json(path, " (run `fvv texture SESSION` first)");
  if (!j.ok()) return j.error();
  FvPackage p;
  const std::string where = path.string();
  try {
    const int version = j->at("version").get<int>();
    if (version != FvPackage::kVersion) {
      return make_error(ErrorCode::kUnsupported, "{}: package version {} (this fvv reads {})", where,
                        version, FvPackage::kVersion);
    }
    p.session = j->at("session").get<std::string>();
    p.fps = j->at("fps").get<double>();
    if (!(std::isfinite(p.fps) && p.fps > 0 && p.fps <= 1000)) {
      return make_error(ErrorCode::kParse, "{}: fps {} is not a frame rate (0 < fps <= 1000)", where, p.fps);
    }
    p.weighting = j->at("weighting").get<std::string>();
    p.alpha = j->at("alpha").get<double>();
    const json& m = j->at("model");
    p.model_resolution = m.at("generic_resolution").get<double>();
    if (!(p.model_resolution >= 0.1 && p.model_resolution <= 4)) {
      return make_error(ErrorCode::kParse, "{}: model.generic_resolution must be in [0.1, 4]", where);
    }
    p.vertices = m.at("vertices").get<int>();
    auto shape = shape_from_json(m.at("shape"), where + ": model.shape");
    if (!shape.ok()) return shape.error();
    p.shape = *shape;
    p.cameras = j->at("cameras").get<std::vector<std::string>>();
    if (p.cameras.empty()) return make_error(ErrorCode::kParse, "{}: no cameras", where);
    const json& b = j->at("bytes_per_frame");
    p.weight_bytes_per_frame = b.at("weights").get<double>();
    p.texture_bytes_per_frame = b.at("textures").get<double>();
    p.raw_bytes_per_frame = b.at("raw_cameras").get<double>();
    for (const json& f : j->at("frames")) {
      FvPackageFrame fr;
      fr.frame = f.at("frame").get<int>();
      fr.trigger = f.at("trigger").get<std::uint64_t>();
      fr.time_s = f.at("time_s").get<double>();
      const auto params = f.at("params").get<std::vector<double>>();
      if (params.size() != fr.params.size()) {
        return make_error(ErrorCode::kParse, "{}: frame {}: {} pose parameters, expected {}", where,
                          fr.frame, params.size(), fr.params.size());
      }
      std::copy(params.begin(), params.end(), fr.params.begin());
      p.frames.push_back(fr);
    }
  } catch (const json::exception& e) {
    return make_error(ErrorCode::kParse, "{}: {}", where, e.what());
  }
  if (p.frames.empty()) return make_error(ErrorCode::kParse, "{}: no frames", where);
  const int v = p.model().num_vertices();
  if (v != p.vertices) {
    return make_error(ErrorCode::kCorrupt, "{}: the model has {} vertices here, the package says {} "
                      "(written by another version of the model generator?)", where, v, p.vertices);
  }
  return p;
}

Status write_shape_json(const body::Shape& shape, const std::filesystem::path& path) {
  return write_file_atomically(path, shape_to_json(shape).dump(1) + "\n");
}

Result<body::Shape> read_shape_json(const std::filesystem::path& path) {
  auto j = read_json(path, " (fvv track writes it into the session it tracks)");
  if (!j.ok()) return j.error();
  return shape_from_json(*j, path.string());
}

Status read_package_weights(const FrameLogReader& log, std::uint64_t trigger, std::size_t bytes,
                            std::vector<std::uint8_t>* rows) {
  const auto i = log.find_by_trigger(trigger);
  if (!i) {
    return make_error(ErrorCode::kCorrupt, "{}: no weights for trigger {} (its record is missing or damaged: `fvv "
                      "texture SESSION` writes the package again)",
                      log.path().string(), trigger);
  }
  FVV_TRY(log.read_bytes(*i, rows));
  if (rows->size() < bytes) {
    return make_error(ErrorCode::kCorrupt, "{}: weights of trigger {} hold {} bytes, expected {}",
                      log.path().string(), trigger, rows->size(), bytes);
  }
  return {};
}

Result<Image> read_package_texture(const FrameLogReader& log, std::uint64_t trigger) {
  const auto i = log.find_by_trigger(trigger);
  if (!i) {
    return make_error(ErrorCode::kCorrupt, "{}: no texture for trigger {} (its record is missing or damaged: `fvv "
                      "texture SESSION` writes the package again)",
                      log.path().string(), trigger);
  }
  FVV_ASSIGN_OR_RETURN(Image tex, log.read(*i));
  if (tex.format != PixelFormat::kRgb8) {
    return make_error(ErrorCode::kCorrupt, "{}: textures must be rgb8", log.path().string());
  }
  return tex;
}

}  // namespace fvv
