// `fvv calibrate intrinsics` as a library function: the --pattern spec (a chessboard or a
// ChArUco board), detection of the target in every image, and the calibration of one camera from
// the views (calibrate.h), with every image that gave no usable view in the report's rejected
// list.
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "core/result.h"
#include "processor/calib/calibrate.h"
#include "processor/calib/charuco.h"
#include "processor/calib/chessboard.h"

namespace fvv::calib {

struct TargetPattern {
  enum class Kind { kChessboard, kCharuco };
  Kind kind = Kind::kChessboard;
  ChessboardPattern chessboard;  // kind == kChessboard
  CharucoPattern charuco;        // kind == kCharuco
  // For messages: "the 9x6 chessboard", "the 9x7-square ChArUco board (DICT_5X5_100)".
  std::string describe() const;
};

// "chessboard:COLSxROWS:SQUARE_MM" (chessboard.h) or
// "charuco:SQUARESxSQUARES:SQUARE_MM:MARKER_MM[:DICT]" (charuco.h). kInvalidArgument naming
// what is wrong.
Result<TargetPattern> parse_target(std::string_view spec);

// The view of one image, or why there is none ("chessboard not found", "3 ChArUco corners from
// 2 markers (need at least 6)", ...): exactly one of view / reason is set.
struct TargetView {
  std::optional<PointView> view;
  std::string reason;
  bool target_seen = false;  // some of the target was detected (a ChArUco marker, a chessboard)
};
TargetView detect_target(const std::string& name, const cv::Mat& grey, const TargetPattern& target,
                         const DetectOptions& detect);

// Reads the images (8-bit grey), detects the target and calibrates; options.width and height
// are set from the images. Every image without a usable view is appended to the report's views
// as rejected with its reason. Errors: an unreadable image (kParse) or one of another size
// (kInvalidArgument), both naming the file; the target found in no image (kNotFound); fewer
// usable views than the method needs (3 for Zhang, 1 for Tsai; kInvalidArgument); and
// calibrate_camera's.
Result<CalibrationReport> calibrate_intrinsics(const std::vector<std::string>& files,
                                               const TargetPattern& target, const DetectOptions& detect,
                                               CalibrateOptions options);

}  // namespace fvv::calib
