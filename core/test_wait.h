// Test helper (header only, for *_test.cpp files): waiting for a condition instead of sleeping
// for a time. A loaded machine under a sanitizer stretches every step: tests wait for what they
// need, with a generous limit, and then check it.
#pragma once

#include <chrono>
#include <thread>

namespace fvv::testing {

// Polls `done` every `every` until it holds or `limit` has passed; whether it held.
template <class Done>
bool wait_until(Done done, std::chrono::milliseconds limit = std::chrono::seconds(5),
                std::chrono::milliseconds every = std::chrono::milliseconds(5)) {
  const auto deadline = std::chrono::steady_clock::now() + limit;
  while (!done()) {
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(every);
  }
  return true;
}

}  // namespace fvv::testing
