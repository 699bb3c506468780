// Upload checksums: SHA-256 (OpenSSL) and CRC32C (Castagnoli, reflected polynomial 0x82F63B78).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

namespace relight::server {

// 32 raw bytes.
std::string Sha256(std::string_view data);

// Incremental CRC32C: start with crc = 0, feed the bytes in order; the standard value (e.g.
// "123456789" -> 0xE3069283).
uint32_t Crc32cExtend(uint32_t crc, std::string_view data);
// 4 bytes, big-endian, as UploadHeader.checksum carries it.
std::string Crc32cBytes(uint32_t crc);

}  // namespace relight::server
