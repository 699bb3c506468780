#include "server/checksum.h"

#include <openssl/sha.h>

#include <array>

namespace relight::server {

std::string Sha256(std::string_view data) {
  unsigned char digest[SHA256_DIGEST_LENGTH];
  SHA256(reinterpret_cast<const unsigned char*>(data.data()), data.size(), digest);
  return std::string(reinterpret_cast<const char*>(digest), sizeof(digest));
}

namespace {
std::array<uint32_t, 256> MakeTable() {
  std::array<uint32_t, 256> table{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
    table[i] = c;
  }
  return table;
}
}  // namespace

uint32_t Crc32cExtend(uint32_t crc, std::string_view data) {
  static const std::array<uint32_t, 256> table = MakeTable();
  uint32_t c = ~crc;
  for (unsigned char b : data) c = table[(c ^ b) & 0xFF] ^ (c >> 8);
  return ~c;
}

std::string Crc32cBytes(uint32_t crc) {
  std::string out(4, '\0');
  out[0] = static_cast<char>((crc >> 24) & 0xFF);
  out[1] = static_cast<char>((crc >> 16) & 0xFF);
  out[2] = static_cast<char>((crc >> 8) & 0xFF);
  out[3] = static_cast<char>(crc & 0xFF);
  return out;
}

}  // namespace relight::server
