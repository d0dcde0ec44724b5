#include "sim/contact_sheet.h"

#include <opencv2/imgproc.hpp>

#include "core/frame_log.h"
#include "core/image.h"

namespace fvv::sim {

Result<cv::Mat> contact_sheet(const Session& session, LogKind kind, int frame, int columns) {
  std::vector<cv::Mat> tiles;
  for (const SessionCamera& cam : session.info().cameras) {
    FVV_ASSIGN_OR_RETURN(std::filesystem::path path, session.log_path(cam.id, kind));
    FVV_ASSIGN_OR_RETURN(std::unique_ptr<FrameLogReader> log, FrameLogReader::open(path));
    if (frame < 0 || static_cast<size_t>(frame) >= log->frame_count()) {
      return make_error(ErrorCode::kOutOfRange, "{}: no frame {} (it has {})", path.string(), frame,
                        log->frame_count());
    }
    FVV_ASSIGN_OR_RETURN(Image img, log->read(static_cast<size_t>(frame)));
    if (img.format != PixelFormat::kRgb8) {
      FVV_ASSIGN_OR_RETURN(img, convert(img, PixelFormat::kRgb8));
    }
    cv::Mat bgr;
    cv::cvtColor(as_mat(img), bgr, cv::COLOR_RGB2BGR);
    cv::putText(bgr, cam.id + "  #" + std::to_string(frame), {6, 16}, cv::FONT_HERSHEY_SIMPLEX,
                0.45, {255, 255, 255}, 1, cv::LINE_AA);
    tiles.push_back(bgr);
  }
  if (tiles.empty()) return make_error(ErrorCode::kNotFound, "the session has no cameras");
  const int w = tiles[0].cols, h = tiles[0].rows;
  const int cols = std::min<int>(columns, static_cast<int>(tiles.size()));
  const int rows = (static_cast<int>(tiles.size()) + cols - 1) / cols;
  cv::Mat sheet(rows * h + (rows - 1) * 4, cols * w + (cols - 1) * 4, CV_8UC3, cv::Scalar(30, 30, 30));
  for (size_t i = 0; i < tiles.size(); ++i) {
    cv::Mat t;
    cv::resize(tiles[i], t, {w, h});
    t.copyTo(sheet(cv::Rect(static_cast<int>(i % cols) * (w + 4), static_cast<int>(i / cols) * (h + 4), w, h)));
  }
  return sheet;
}

}  // namespace fvv::sim
