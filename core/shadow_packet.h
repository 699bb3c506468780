// Shadow-ray packets of point-like lights (point, spot, directional, zero-size area): the
// classification and ray generation of 16 surface points at once, and the store of their answers,
// the inner loop of a visibility pass (core/visibility.cpp). One definition of the arithmetic (the
// template in core/shadow_packet_lanes.h), compiled for SSE2 (baseline x86-64) and for AVX-512; the
// CPU picks at run time. Both give the same bits (IEEE add, mul, div and sqrt; no FMA contraction).
#pragma once

#include <cstddef>
#include <cstdint>

#include "core/packet_layout.h"  // no other project header: see there

namespace relight {

// The light-dependent constants of a point-like pass, in the BVH frame, in float.
struct PointLikeConsts {
  bool directional = false, spot = false;
  float lx = 0, ly = 0, lz = 0;  // light position
  float tx = 0, ty = 0, tz = 0;  // directional: unit direction toward the light
  float ax = 0, ay = 0, az = 0;  // spot axis
  float cos_outer = 0;           // spot
  float range = 0;               // the largest float <= the light's range (float > range exact)
  float light_error = 0;         // float error bound of the light point (SpawnShadowRay's rule)
  float factor = 0;              // VisibilityOptions::footprint_factor
  float max_error = 0;           // VisibilityInput::occluder_max_error
  float gamma8 = 0;              // FloatGamma(8) in float: the offset's float part is gamma8 |p|_1
};

// Per-lane outcome of one packet, as 16-bit lane masks (bit i = lane i).
struct PacketOutcome {
  unsigned trace = 0;   // a ray: valid lane of the packet
  unsigned lit = 0;     // the light is within the offset bound: V = 1, no ray
  unsigned range = 0;   // beyond the light's range: V = 0
  unsigned cone = 0;    // outside the spot cone: V = 0
  unsigned facing = 0;  // n . wi <= 0, or exactly at the light: V = 0
};

// Classifies the enabled lanes of `in` (enable[i] = -1; null: every non-empty lane) and builds
// the packet's rays. This is SpawnShadowRay + ClassifyPoint for point-like lights, in float: the
// point is stored in float (the ray origin is float anyway), every float rounding here is below
// 1e-6 relative, far inside the offset (>= 8 u |p|_1 + a fraction of the footprint); the facing
// test n . wi > 0 keeps its sign for n . wi down to ~1e-6 (test GrazingLightNoAcneAndFacing-
// AwayTracesNothing). The rays' operations and their order are those of the scalar form, so every
// lane's ray has the same bits as one-ray-at-a-time float code. Lanes that trace no ray hold zeros
// in `out` and valid[i] = 0.
PacketOutcome GeneratePacket(const PointLikeConsts& k, const PointPacket16& in,
                             const int32_t* enable, ShadowPacket16* out, int32_t* valid);

// Writes the visibility of every lane `o` decided (traced, lit, out of range, outside the cone,
// facing away) to out[in.pixel[i]]: 1 where the light is reached (lit, or traced and not blocked:
// tfar[i] not negative after SceneBvh::Occluded16), 0 otherwise. Other lanes write nothing.
void StorePacketVisibility(const PointPacket16& in, const float* tfar, const PacketOutcome& o,
                           float* out);

// Appends the lanes `lanes` (bit i = lane i) of a generated packet to a ray stream in RTCRay
// layout, in lane order, and their pixels to `out_pixel`; returns n + the number of lanes. The
// rays' bits are copied unchanged (the stream traces the packet path's very rays). `out` and
// `out_pixel` must have room for n + 16 entries: the AVX-512 build stores whole groups of four
// rays and all sixteen pixels, and what lies past the returned count is scratch.
size_t AppendToStream(const ShadowPacket16& rays, const int32_t* pixel, unsigned lanes,
                      ShadowRay1* out, int32_t* out_pixel, size_t n);

// The instruction set GeneratePacket runs on this CPU: "avx512" or "sse2".
const char* ShadowPacketIsa();

namespace internal {
// The two builds, for tests that compare them. GeneratePacketAvx512 (core/shadow_packet_avx512.cpp)
// only where the CPU has AVX-512F (ShadowPacketIsa() == "avx512").
PacketOutcome GeneratePacketSse2(const PointLikeConsts& k, const PointPacket16& in,
                                 const int32_t* enable, ShadowPacket16* out, int32_t* valid);
PacketOutcome GeneratePacketAvx512(const PointLikeConsts& k, const PointPacket16& in,
                                   const int32_t* enable, ShadowPacket16* out, int32_t* valid);
void StorePacketVisibilityScalar(const PointPacket16& in, const float* tfar, const PacketOutcome& o,
                                 float* out);
void StorePacketVisibilityAvx512(const PointPacket16& in, const float* tfar, const PacketOutcome& o,
                                 float* out);
size_t AppendToStreamSse2(const ShadowPacket16& rays, const int32_t* pixel, unsigned lanes,
                          ShadowRay1* out, int32_t* out_pixel, size_t n);
size_t AppendToStreamAvx512(const ShadowPacket16& rays, const int32_t* pixel, unsigned lanes,
                            ShadowRay1* out, int32_t* out_pixel, size_t n);
}  // namespace internal

}  // namespace relight
