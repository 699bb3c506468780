// Plain structure-of-arrays packets of sixteen lanes shared by the visibility pass, the BVH wrapper
// and the SIMD packet generators (core/shadow_packet*.cpp). Deliberately free of other headers:
// core/shadow_packet_avx512.cpp is compiled for AVX-512 and must not instantiate any inline code
// (Eigen, OpenCV, the standard library) that baseline translation units share at link time.
#pragma once

#include <cstdint>

namespace relight {

// Sixteen shadow rays in structure-of-arrays form, the memory layout of Embree's RTCRay16 (checked
// by static_asserts in bvh.cpp), so a caller can generate rays straight into the packet that
// Embree traces. On return from SceneBvh::Occluded16 a valid lane's tfar is negative (-inf) when
// the ray was blocked; invalid lanes are not read for hits and not written.
struct alignas(64) ShadowPacket16 {
  float org_x[16], org_y[16], org_z[16];
  float tnear[16];
  float dir_x[16], dir_y[16], dir_z[16];
  float time[16];
  float tfar[16];
  uint32_t mask[16];  // all ones (a zero mask returns no hits in Debian's build)
  uint32_t id[16];
  uint32_t flags[16];
};

// One shadow ray in Embree's RTCRay layout (checked in bvh.cpp), for streams: SceneBvh::
// OccludedStream traces an array of them in place (tfar < 0 on return: blocked).
struct ShadowRay1 {
  float org_x, org_y, org_z;
  float tnear;
  float dir_x, dir_y, dir_z;
  float time;
  float tfar;
  uint32_t mask;  // all ones
  uint32_t id;
  uint32_t flags;
};

// Sixteen foreground points in structure-of-arrays form: one shadow-ray packet of a point-like
// light (16 SSE lanes = 4 x 4). Lanes past the end of a tile row have pixel = -1. 512 bytes: the
// offset's float part, gamma(8) |p|_1, is not stored but recomputed by the generator from the
// point (a pass reads every packet once and waits on memory, not on arithmetic).
struct alignas(64) PointPacket16 {
  float px[16], py[16], pz[16];  // VisibilityPoint::p
  float nx[16], ny[16], nz[16];  // VisibilityPoint::n
  float footprint[16];           // VisibilityPoint::footprint
  int32_t pixel[16];             // VisibilityPoint::pixel, -1 = empty lane
};

}  // namespace relight
