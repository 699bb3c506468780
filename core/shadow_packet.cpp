#include "core/shadow_packet.h"

#include <emmintrin.h>  // SSE2 (baseline x86-64)

#include <bit>

namespace relight {
namespace {

#include "core/shadow_packet_lanes.h"

// Four lanes per step; masks are all-ones / all-zeros floats, as SSE compares return them.
struct Sse2 {
  using V = __m128;
  using M = __m128;
  static constexpr int kWidth = 4;
  static V Zero() { return _mm_setzero_ps(); }
  static V Set(float x) { return _mm_set1_ps(x); }
  static V Load(const float* p) { return _mm_load_ps(p); }
  static V Add(V a, V b) { return _mm_add_ps(a, b); }
  static V Sub(V a, V b) { return _mm_sub_ps(a, b); }
  static V Mul(V a, V b) { return _mm_mul_ps(a, b); }
  static V Div(V a, V b) { return _mm_div_ps(a, b); }
  static V Sqrt(V a) { return _mm_sqrt_ps(a); }
  static V Neg(V a) { return _mm_xor_ps(a, _mm_set1_ps(-0.0f)); }
  static V Abs(V a) { return _mm_andnot_ps(_mm_set1_ps(-0.0f), a); }
  static M Gt(V a, V b) { return _mm_cmpgt_ps(a, b); }
  static M Ngt(V a, V b) { return _mm_cmpngt_ps(a, b); }
  static M None() { return _mm_setzero_ps(); }
  static M And(M a, M b) { return _mm_and_ps(a, b); }
  static M AndNot(M a, M b) { return _mm_andnot_ps(a, b); }
  static M Or(M a, M b) { return _mm_or_ps(a, b); }
  static M Occupied(const int32_t* pixel) {
    const __m128i p = _mm_load_si128(reinterpret_cast<const __m128i*>(pixel));
    return _mm_castsi128_ps(_mm_cmpgt_epi32(p, _mm_set1_epi32(-1)));
  }
  static M Enabled(const int32_t* enable) {
    return _mm_load_ps(reinterpret_cast<const float*>(enable));
  }
  static V Keep(M m, V v) { return _mm_and_ps(m, v); }
  static void Store(float* p, V v) { _mm_store_ps(p, v); }
  static void StoreInt(uint32_t* p, int x) {
    _mm_store_si128(reinterpret_cast<__m128i*>(p), _mm_set1_epi32(x));
  }
  static void StoreMask(int32_t* p, M m) {
    _mm_store_si128(reinterpret_cast<__m128i*>(p), _mm_castps_si128(m));
  }
  static unsigned Bits(M m) { return static_cast<unsigned>(_mm_movemask_ps(m)); }
};

using Generator = PacketOutcome (*)(const PointLikeConsts&, const PointPacket16&, const int32_t*,
                                    ShadowPacket16*, int32_t*);

bool HasAvx512() {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx512f");
}

using Storer = void (*)(const PointPacket16&, const float*, const PacketOutcome&, float*);

// Chosen once per process (the CPU does not change under it).
Generator Selected() {
  static const Generator g =
      HasAvx512() ? internal::GeneratePacketAvx512 : internal::GeneratePacketSse2;
  return g;
}
using Appender = size_t (*)(const ShadowPacket16&, const int32_t*, unsigned, ShadowRay1*, int32_t*,
                            size_t);
Appender SelectedAppender() {
  static const Appender a =
      HasAvx512() ? internal::AppendToStreamAvx512 : internal::AppendToStreamSse2;
  return a;
}
Storer SelectedStorer() {
  static const Storer s =
      HasAvx512() ? internal::StorePacketVisibilityAvx512 : internal::StorePacketVisibilityScalar;
  return s;
}

}  // namespace

namespace internal {
PacketOutcome GeneratePacketSse2(const PointLikeConsts& k, const PointPacket16& in,
                                 const int32_t* enable, ShadowPacket16* out, int32_t* valid) {
  return GenerateLanes<Sse2>(k, in, enable, out, valid);
}

void StorePacketVisibilityScalar(const PointPacket16& in, const float* tfar, const PacketOutcome& o,
                                 float* out) {
  const unsigned written = o.trace | o.lit | o.range | o.cone | o.facing;
  for (int i = 0; i < 16; ++i) {
    if (!((written >> i) & 1u)) continue;
    const bool lit = ((o.lit >> i) & 1u) || (((o.trace >> i) & 1u) && !(tfar[i] < 0.0f));
    out[in.pixel[i]] = lit ? 1.0f : 0.0f;
  }
}

// Each group of four lanes is transposed from structure-of-arrays into three 16-byte rows per ray
// (org+tnear, dir+time, tfar+mask+id+flags), and the rows of the appended lanes are stored at the
// stream's end, one lane at a time.
size_t AppendToStreamSse2(const ShadowPacket16& r, const int32_t* pixel, unsigned lanes,
                          ShadowRay1* out, int32_t* out_pixel, size_t n) {
  static_assert(sizeof(ShadowRay1) == 12 * sizeof(float));
  lanes &= 0xFFFFu;
  for (int g = 0; g < 16 && (lanes >> g) != 0; g += 4) {
    const unsigned group = (lanes >> g) & 0xFu;
    if (group == 0) continue;
    __m128 a0 = _mm_load_ps(r.org_x + g), a1 = _mm_load_ps(r.org_y + g),
           a2 = _mm_load_ps(r.org_z + g), a3 = _mm_load_ps(r.tnear + g);
    __m128 b0 = _mm_load_ps(r.dir_x + g), b1 = _mm_load_ps(r.dir_y + g),
           b2 = _mm_load_ps(r.dir_z + g), b3 = _mm_load_ps(r.time + g);
    __m128 c0 = _mm_load_ps(r.tfar + g),
           c1 = _mm_load_ps(reinterpret_cast<const float*>(r.mask + g)),
           c2 = _mm_load_ps(reinterpret_cast<const float*>(r.id + g)),
           c3 = _mm_load_ps(reinterpret_cast<const float*>(r.flags + g));
    _MM_TRANSPOSE4_PS(a0, a1, a2, a3);
    _MM_TRANSPOSE4_PS(b0, b1, b2, b3);
    _MM_TRANSPOSE4_PS(c0, c1, c2, c3);
    const __m128 rows[4][3] = {{a0, b0, c0}, {a1, b1, c1}, {a2, b2, c2}, {a3, b3, c3}};
    for (unsigned l = group; l != 0; l &= l - 1) {
      const int j = std::countr_zero(l);
      float* dst = reinterpret_cast<float*>(out + n);
      _mm_storeu_ps(dst, rows[j][0]);
      _mm_storeu_ps(dst + 4, rows[j][1]);
      _mm_storeu_ps(dst + 8, rows[j][2]);
      out_pixel[n] = pixel[g + j];
      ++n;
    }
  }
  return n;
}
}  // namespace internal

size_t AppendToStream(const ShadowPacket16& rays, const int32_t* pixel, unsigned lanes,
                      ShadowRay1* out, int32_t* out_pixel, size_t n) {
  return SelectedAppender()(rays, pixel, lanes, out, out_pixel, n);
}

PacketOutcome GeneratePacket(const PointLikeConsts& k, const PointPacket16& in,
                             const int32_t* enable, ShadowPacket16* out, int32_t* valid) {
  return Selected()(k, in, enable, out, valid);
}

void StorePacketVisibility(const PointPacket16& in, const float* tfar, const PacketOutcome& o,
                           float* out) {
  SelectedStorer()(in, tfar, o, out);
}

const char* ShadowPacketIsa() { return HasAvx512() ? "avx512" : "sse2"; }

}  // namespace relight
