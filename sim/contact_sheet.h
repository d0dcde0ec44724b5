// A contact sheet: every camera of a session at one instant, tiled with labels, for a person to
// look at (fvv demo, fvv sim render --contact-sheet).
#pragma once

#include <filesystem>

#include <opencv2/core.hpp>

#include "core/result.h"
#include "core/session.h"

namespace fvv::sim {

// BGR 8-bit, cameras in session order, `columns` per row, each tile labelled with the camera id
// and frame. kNotFound for a missing log, kOutOfRange when a camera's log has no frame `frame`.
Result<cv::Mat> contact_sheet(const Session& session, LogKind kind, int frame, int columns = 4);

}  // namespace fvv::sim
