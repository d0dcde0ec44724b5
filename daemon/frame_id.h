// Trigger indices from a GigE Vision camera's frame ids (camera_aravis.cpp): the first frame
// after a stream starts takes the latest pulse's index, and every later frame the index of the
// one before plus the ids between them (a gap of n ids: n - 1 frames lost). The 16-bit block id
// wraps from 65535 to 1 (id 0 is never sent). An id seen again is a duplicate delivery, not a
// pulse; an id that goes back otherwise (the camera restarted its count) anchors again on the
// latest pulse, never on or before the last frame's index.
#pragma once

#include <algorithm>
#include <cstdint>
#include <optional>

namespace fvv::daemon {

class FrameIdIndexer {
 public:
  // A new stream: the next frame is anchored on the latest pulse.
  void restart() { anchored_ = false; }

  // The trigger index of the frame with block id `id` when the latest pulse's index is
  // `latest_pulse`; nullopt for a duplicate. Frames skipped are added to *lost.
  std::optional<std::uint64_t> next(std::uint64_t id, std::uint64_t latest_pulse, std::uint64_t* lost) {
    if (!anchored_) {
      anchored_ = true;
      index_ = latest_pulse;
    } else if (id == last_id_) {
      return std::nullopt;
    } else if (id > last_id_) {
      *lost += id - last_id_ - 1;
      index_ += id - last_id_;
    } else if (last_id_ >= kWrapZone && last_id_ <= 65535 && id < 65536 - kWrapZone) {
      // 65535 -> 1 is one step (id 0 is never sent; a camera that sends it: 65535 -> 0 one step).
      const std::uint64_t step = id == 0 ? 65536 - last_id_ : id + 65535 - last_id_;
      *lost += step - 1;
      index_ += step;
    } else {
      index_ = std::max(latest_pulse, index_ + 1);
    }
    last_id_ = id;
    return index_;
  }

 private:
  // A wrap is from the top of the 16-bit range to its bottom: from 64,512 or above to below 1,024.
  static constexpr std::uint64_t kWrapZone = 65536 - 1024;
  bool anchored_ = false;
  std::uint64_t index_ = 0, last_id_ = 0;
};

}  // namespace fvv::daemon
