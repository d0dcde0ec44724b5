// CRC-32C (Castagnoli, polynomial 0x1EDC6F41, reflected 0x82F63B78), the checksum of the frame
// log (docs/frame_log.md). Same parameters as iSCSI, ext4 metadata and SSE4.2's crc32
// instruction: initial value 0xFFFFFFFF, reflected input and output, final XOR 0xFFFFFFFF.
// Check value: crc32c("123456789") == 0xE3069283.
//
// The hardware path (SSE4.2 crc32, chosen at run time) and the table-driven one (slicing-by-8)
// give identical results. Threads: every function is pure and may run concurrently.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

namespace fvv {

// CRC-32C of `bytes`.
std::uint32_t crc32c(std::span<const std::uint8_t> bytes);

// Continues a CRC over more bytes: crc32c_extend(crc32c(a), b) == crc32c(a followed by b).
// crc32c_extend(0, x) == crc32c(x).
std::uint32_t crc32c_extend(std::uint32_t crc, std::span<const std::uint8_t> bytes);

// The table-driven implementation alone (for tests and for CPUs without SSE4.2).
std::uint32_t crc32c_extend_portable(std::uint32_t crc, std::span<const std::uint8_t> bytes);

// True when crc32c uses the SSE4.2 instruction on this CPU.
bool crc32c_is_hardware_accelerated();

}  // namespace fvv
