// The SSE2 and AVX-512 builds of the shadow-packet generator give the same bits, lane for lane,
// for every kind of point-like light and every decision (traced, lit without a ray, out of range,
// outside the cone, facing away, at the light, empty and disabled lanes), both stores of a
// packet's answers write what the rule says, and both stream writers copy the lanes they are
// given.
#include "core/shadow_packet.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <iterator>
#include <numeric>
#include <random>
#include <string>
#include <vector>

namespace relight {
namespace {

PointPacket16 RandomPacket(std::mt19937& rng, const PointLikeConsts& k) {
  std::uniform_real_distribution<float> pos(-2.0f, 2.0f), unit(-1.0f, 1.0f), fp(1e-4f, 1e-2f);
  PointPacket16 p;
  for (int i = 0; i < 16; ++i) {
    p.px[i] = pos(rng), p.py[i] = pos(rng), p.pz[i] = pos(rng);
    float nx = unit(rng), ny = unit(rng), nz = unit(rng);
    const float len = std::sqrt(nx * nx + ny * ny + nz * nz);
    if (len > 0) nx /= len, ny /= len, nz /= len;
    p.nx[i] = nx, p.ny[i] = ny, p.nz[i] = nz;
    p.footprint[i] = fp(rng);
    p.pixel[i] = i;
  }
  p.pixel[5] = -1;  // an empty lane
  // A point exactly at the light, and one within the offset bound of it (lit without a ray).
  p.px[7] = k.lx, p.py[7] = k.ly, p.pz[7] = k.lz;
  p.px[9] = k.lx + 1e-4f, p.py[9] = k.ly, p.pz[9] = k.lz;
  return p;
}

int CountBits(unsigned x) {
  int n = 0;
  for (; x != 0; x &= x - 1) ++n;
  return n;
}

struct Generated {
  PacketOutcome o;
  ShadowPacket16 rays;
  int32_t valid[16];
};

template <typename F>
Generated Generate(F f, const PointLikeConsts& k, const PointPacket16& in, const int32_t* enable) {
  Generated r;
  std::memset(&r.rays, 0xAB, sizeof(r.rays));  // every byte must be written
  std::memset(r.valid, 0xAB, sizeof(r.valid));
  r.o = f(k, in, enable, &r.rays, r.valid);
  return r;
}

PointLikeConsts Light(const std::string& kind) {
  PointLikeConsts k;
  k.lx = 0.3f, k.ly = -0.2f, k.lz = 1.5f;
  // "unbounded": no range at all (the generator then skips the distance's square root).
  k.range = kind == "range" ? 2.0f : kind == "unbounded" ? INFINITY : 3.4e38f;
  k.light_error = 1e-6f;
  k.factor = 0.5f;
  k.max_error = 1e-5f;
  k.gamma8 = 1e-6f;  // larger than FloatGamma(8), so that the float part moves the rays visibly
  if (kind == "directional") {
    k.directional = true;
    k.tx = 0.0f, k.ty = 0.6f, k.tz = 0.8f;
  }
  if (kind == "spot") {
    k.spot = true;
    k.ax = 0.0f, k.ay = 0.0f, k.az = -1.0f;
    k.cos_outer = 0.7f;
  }
  return k;
}

TEST(ShadowPacket, Avx512BuildEqualsSse2BuildBitForBit) {
  if (std::string(ShadowPacketIsa()) != "avx512") GTEST_SKIP() << "no AVX-512F on this CPU";
  std::mt19937 rng(20261214);
  PacketOutcome seen;  // every decision must occur at least once over the packets
  for (const char* kind : {"point", "unbounded", "range", "spot", "directional"}) {
    const PointLikeConsts k = Light(kind);
    for (int trial = 0; trial < 200; ++trial) {
      const PointPacket16 in = RandomPacket(rng, k);
      alignas(64) int32_t enable[16];
      for (int i = 0; i < 16; ++i) enable[i] = (trial % 3 == 0 && i % 4 == 1) ? 0 : -1;
      const int32_t* en = trial % 2 == 0 ? enable : nullptr;
      const Generated a = Generate(internal::GeneratePacketSse2, k, in, en);
      const Generated b = Generate(internal::GeneratePacketAvx512, k, in, en);
      ASSERT_EQ(a.o.trace, b.o.trace) << kind << " trial " << trial;
      ASSERT_EQ(a.o.lit, b.o.lit);
      ASSERT_EQ(a.o.range, b.o.range);
      ASSERT_EQ(a.o.cone, b.o.cone);
      ASSERT_EQ(a.o.facing, b.o.facing);
      ASSERT_EQ(std::memcmp(&a.rays, &b.rays, sizeof(a.rays)), 0) << kind << " trial " << trial;
      ASSERT_EQ(std::memcmp(a.valid, b.valid, sizeof(a.valid)), 0);
      for (int i = 0; i < 16; ++i) {
        EXPECT_TRUE(std::isfinite(a.rays.org_x[i]) && std::isfinite(a.rays.dir_z[i]));
        EXPECT_EQ(a.valid[i] != 0, ((a.o.trace >> i) & 1u) != 0);
      }
      seen.trace |= a.o.trace, seen.lit |= a.o.lit, seen.range |= a.o.range;
      seen.cone |= a.o.cone, seen.facing |= a.o.facing;
    }
  }
  EXPECT_NE(seen.trace, 0u);
  EXPECT_NE(seen.lit, 0u);
  EXPECT_NE(seen.range, 0u);
  EXPECT_NE(seen.cone, 0u);
  EXPECT_NE(seen.facing, 0u);
}

// A light without range skips the distance's square root: exactly the packets of a light whose
// range no point reaches (3.4e38, where the square root is taken and compared), bit for bit, in
// the build every CPU runs (SSE2) and, where present, the AVX-512 one.
TEST(ShadowPacket, UnboundedLightEqualsOneOfHugeRange) {
  std::mt19937 rng(20261223);
  std::vector<PacketOutcome (*)(const PointLikeConsts&, const PointPacket16&, const int32_t*,
                                ShadowPacket16*, int32_t*)>
      builds{internal::GeneratePacketSse2};
  if (std::string(ShadowPacketIsa()) == "avx512") builds.push_back(internal::GeneratePacketAvx512);
  int traced = 0;
  for (auto* build : builds) {
    const PointLikeConsts unbounded = Light("unbounded"), huge = Light("point");
    ASSERT_TRUE(std::isinf(unbounded.range));
    ASSERT_FALSE(std::isinf(huge.range));
    for (int trial = 0; trial < 200; ++trial) {
      const PointPacket16 in = RandomPacket(rng, unbounded);
      const Generated a = Generate(build, unbounded, in, nullptr);
      const Generated b = Generate(build, huge, in, nullptr);
      ASSERT_EQ(a.o.trace, b.o.trace) << "trial " << trial;
      ASSERT_EQ(a.o.lit, b.o.lit);
      ASSERT_EQ(a.o.range, 0u);
      ASSERT_EQ(b.o.range, 0u);
      ASSERT_EQ(a.o.facing, b.o.facing);
      ASSERT_EQ(std::memcmp(&a.rays, &b.rays, sizeof(a.rays)), 0) << "trial " << trial;
      ASSERT_EQ(std::memcmp(a.valid, b.valid, sizeof(a.valid)), 0);
      traced += CountBits(a.o.trace);
    }
  }
  EXPECT_GT(traced, 1000);
}

// The result store: every decided lane writes 1 (lit without a ray, or traced and not blocked) or
// 0 (blocked, out of range, outside the cone, facing away) at its own pixel; no other pixel is
// touched. Each build against the rule written out here, on scattered pixels of a 64 x 64 plane.
TEST(ShadowPacket, StoreWritesEachDecidedLaneAtItsPixel) {
  std::mt19937 rng(20261220);
  std::uniform_int_distribution<int> kind(0, 5), sign(0, 3);
  const float kUntouched = 7.0f;
  int ones = 0, zeros = 0;
  for (int trial = 0; trial < 300; ++trial) {
    alignas(64) PointPacket16 in{};
    alignas(64) float tfar[16];
    PacketOutcome o;
    std::vector<int> pixels(64 * 64);
    std::iota(pixels.begin(), pixels.end(), 0);
    std::shuffle(pixels.begin(), pixels.end(), rng);
    float expected[64 * 64];
    std::fill(std::begin(expected), std::end(expected), kUntouched);
    for (int i = 0; i < 16; ++i) {
      in.pixel[i] = pixels[i];
      const int s = sign(rng);  // blocked (-inf or a negative value), free, or 0
      tfar[i] = s == 0 ? -INFINITY : s == 1 ? -0.5f : s == 2 ? 3.0f : 0.0f;
      const unsigned bit = 1u << i;
      // One decision per lane, or none (an empty or disabled lane).
      unsigned* decisions[] = {&o.trace, &o.lit, &o.range, &o.cone, &o.facing};
      const int k = kind(rng);
      if (k >= 5) {
        in.pixel[i] = i % 2 == 0 ? -1 : pixels[i];
        continue;
      }
      *decisions[k] |= bit;
      const bool lit = (o.lit & bit) || ((o.trace & bit) && !(tfar[i] < 0.0f));
      expected[in.pixel[i]] = lit ? 1.0f : 0.0f;
      (lit ? ones : zeros) += 1;
    }
    std::vector<void (*)(const PointPacket16&, const float*, const PacketOutcome&, float*)> builds{
        internal::StorePacketVisibilityScalar, StorePacketVisibility};
    if (std::string(ShadowPacketIsa()) == "avx512")
      builds.push_back(internal::StorePacketVisibilityAvx512);
    for (auto* store : builds) {
      std::vector<float> out(64 * 64, kUntouched);
      store(in, tfar, o, out.data());
      for (int p = 0; p < 64 * 64; ++p) ASSERT_EQ(out[p], expected[p]) << "trial " << trial;
    }
  }
  EXPECT_GT(ones, 100);
  EXPECT_GT(zeros, 100);
}

// The stream writer: the chosen lanes, in lane order, each ray's twelve fields bit for bit as in
// the packet and its pixel; nothing before the stream's start (n) nor from n + 16 on is touched
// (the scratch a caller must provide is 16 entries). Every build, on
// random packets (distinct bit patterns per field and lane) and lane sets (none, all, one, any).
TEST(ShadowPacket, AppendToStreamCopiesTheChosenLanesInOrder) {
  std::mt19937 rng(20261222);
  std::uniform_int_distribution<uint32_t> bits;
  using Append =
      size_t (*)(const ShadowPacket16&, const int32_t*, unsigned, ShadowRay1*, int32_t*, size_t);
  std::vector<Append> builds{internal::AppendToStreamSse2, AppendToStream};
  if (std::string(ShadowPacketIsa()) == "avx512") builds.push_back(internal::AppendToStreamAvx512);
  int appended = 0;
  for (int trial = 0; trial < 400; ++trial) {
    alignas(64) ShadowPacket16 rays;
    uint32_t* words = reinterpret_cast<uint32_t*>(&rays);
    for (size_t w = 0; w < sizeof(rays) / 4; ++w) words[w] = bits(rng);
    alignas(64) int32_t pixel[16];
    for (int i = 0; i < 16; ++i) pixel[i] = static_cast<int32_t>(bits(rng) >> 1);
    const unsigned lanes = trial == 0   ? 0u
                           : trial == 1 ? 0xFFFFu
                           : trial < 18 ? 1u << (trial - 2)
                                        : bits(rng) & 0xFFFFu;
    const size_t start = static_cast<size_t>(trial % 7);
    for (Append append : builds) {
      ShadowRay1 out[7 + 16 + 16];
      int32_t out_pixel[7 + 16 + 16];
      std::memset(out, 0xCD, sizeof(out));
      std::memset(out_pixel, 0xCD, sizeof(out_pixel));
      const size_t end = append(rays, pixel, lanes, out, out_pixel, start);
      size_t k = start;
      for (int i = 0; i < 16; ++i) {
        if (!((lanes >> i) & 1u)) continue;
        const ShadowRay1& r = out[k];
        // Field f of RTCRay layout is word f of the ray; in the packet, word 16 f + lane.
        const uint32_t* got = reinterpret_cast<const uint32_t*>(&r);
        for (int f = 0; f < 12; ++f)
          ASSERT_EQ(got[f], words[16 * f + i])
              << "trial " << trial << " lane " << i << " field " << f;
        ASSERT_EQ(out_pixel[k], pixel[i]);
        ++k;
        ++appended;
      }
      ASSERT_EQ(end, k) << "trial " << trial;
      for (size_t j = 0; j < std::size(out); ++j) {
        if (j >= start && j < start + 16) continue;
        const uint8_t* b = reinterpret_cast<const uint8_t*>(&out[j]);
        for (size_t x = 0; x < sizeof(ShadowRay1); ++x) ASSERT_EQ(b[x], 0xCD) << "ray " << j;
        ASSERT_EQ(static_cast<uint32_t>(out_pixel[j]), 0xCDCDCDCDu) << "pixel " << j;
      }
    }
  }
  EXPECT_GT(appended, 1000);
}

}  // namespace
}  // namespace relight
