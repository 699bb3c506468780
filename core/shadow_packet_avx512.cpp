// The AVX-512 build of GeneratePacket. This file alone is compiled with -mavx512f (and
// -ffp-contract=off, so that no multiply-add is fused and the bits equal the SSE2 build's); it is
// reached only through the run-time check in core/shadow_packet.cpp.
#include <immintrin.h>

#include "core/shadow_packet.h"

namespace relight {
namespace {

#include "core/shadow_packet_lanes.h"

// All sixteen lanes in one step; masks are AVX-512 mask registers.
struct Avx512 {
  using V = __m512;
  using M = __mmask16;
  static constexpr int kWidth = 16;
  static V Zero() { return _mm512_setzero_ps(); }
  static V Set(float x) { return _mm512_set1_ps(x); }
  static V Load(const float* p) { return _mm512_load_ps(p); }
  static V Add(V a, V b) { return _mm512_add_ps(a, b); }
  static V Sub(V a, V b) { return _mm512_sub_ps(a, b); }
  static V Mul(V a, V b) { return _mm512_mul_ps(a, b); }
  static V Div(V a, V b) { return _mm512_div_ps(a, b); }
  // The zero-masked form with a full mask: GCC 12's _mm512_sqrt_ps trips -Wmaybe-uninitialized
  // on its own undefined pass-through operand.
  static V Sqrt(V a) { return _mm512_maskz_sqrt_ps(0xFFFF, a); }
  static V Neg(V a) {
    return _mm512_castsi512_ps(
        _mm512_xor_epi32(_mm512_castps_si512(a), _mm512_set1_epi32(INT32_MIN)));
  }
  static V Abs(V a) {
    return _mm512_castsi512_ps(
        _mm512_and_epi32(_mm512_castps_si512(a), _mm512_set1_epi32(INT32_MAX)));
  }
  static M Gt(V a, V b) { return _mm512_cmp_ps_mask(a, b, _CMP_GT_OQ); }
  static M Ngt(V a, V b) { return _mm512_cmp_ps_mask(a, b, _CMP_NGT_UQ); }
  static M None() { return 0; }
  static M And(M a, M b) { return static_cast<M>(a & b); }
  static M AndNot(M a, M b) { return static_cast<M>(~a & b); }
  static M Or(M a, M b) { return static_cast<M>(a | b); }
  static M Occupied(const int32_t* pixel) {
    return _mm512_cmpgt_epi32_mask(_mm512_load_si512(pixel), _mm512_set1_epi32(-1));
  }
  static M Enabled(const int32_t* enable) {
    return _mm512_cmpeq_epi32_mask(_mm512_loadu_si512(enable), _mm512_set1_epi32(-1));
  }
  static V Keep(M m, V v) { return _mm512_maskz_mov_ps(m, v); }
  static void Store(float* p, V v) { _mm512_store_ps(p, v); }
  static void StoreInt(uint32_t* p, int x) { _mm512_store_si512(p, _mm512_set1_epi32(x)); }
  static void StoreMask(int32_t* p, M m) {
    _mm512_storeu_si512(p, _mm512_maskz_mov_epi32(m, _mm512_set1_epi32(-1)));
  }
  static unsigned Bits(M m) { return static_cast<unsigned>(m); }
};

// The rows of rays 4Q .. 4Q + 3 (quarter Q of the transposed field vectors) at dst + 12 (4Q + j).
template <int Q>
void StoreQuarter(const __m512 a[4], const __m512 b[4], const __m512 c[4], float* dst) {
  for (int j = 0; j < 4; ++j) {
    float* ray = dst + 12 * (4 * Q + j);
    _mm_storeu_ps(ray, _mm512_maskz_extractf32x4_ps(0xF, a[j], Q));
    _mm_storeu_ps(ray + 4, _mm512_maskz_extractf32x4_ps(0xF, b[j], Q));
    _mm_storeu_ps(ray + 8, _mm512_maskz_extractf32x4_ps(0xF, c[j], Q));
  }
}

}  // namespace

namespace internal {

PacketOutcome GeneratePacketAvx512(const PointLikeConsts& k, const PointPacket16& in,
                                   const int32_t* enable, ShadowPacket16* out, int32_t* valid) {
  return GenerateLanes<Avx512>(k, in, enable, out, valid);
}

// One masked scatter instead of sixteen branches: the decided lanes' pixels are distinct (each
// surface point is in one lane of one packet), so the scatter's order does not matter.
void StorePacketVisibilityAvx512(const PointPacket16& in, const float* tfar, const PacketOutcome& o,
                                 float* out) {
  const __mmask16 written = static_cast<__mmask16>(o.trace | o.lit | o.range | o.cone | o.facing);
  const __mmask16 blocked =
      _mm512_cmp_ps_mask(_mm512_loadu_ps(tfar), _mm512_setzero_ps(), _CMP_LT_OQ);
  const __mmask16 lit = static_cast<__mmask16>(o.lit | (o.trace & ~blocked));
  const __m512 value = _mm512_maskz_mov_ps(lit, _mm512_set1_ps(1.0f));
  _mm512_mask_i32scatter_ps(out, written, _mm512_load_si512(in.pixel), value, 4);
}

// The appended lanes are compressed to the front of each of the twelve field vectors (so lane j
// of every vector belongs to the j-th appended ray), each 128-bit quarter is transposed 4 x 4 into
// the three 16-byte rows of four rays, and whole groups of four rays are stored: about a third of
// the SSE2 build's shuffles and no branch per lane.
size_t AppendToStreamAvx512(const ShadowPacket16& r, const int32_t* pixel, unsigned lanes,
                            ShadowRay1* out, int32_t* out_pixel, size_t n) {
  const __mmask16 m = static_cast<__mmask16>(lanes);
  // The builtin, not <bit> (no standard header here, core/packet_layout.h): -mavx512f implies
  // POPCNT in GCC, so it is one instruction.
  const int count = __builtin_popcount(lanes & 0xFFFFu);
  if (count == 0) return n;
  auto take = [m](const void* field) {
    return _mm512_maskz_compress_ps(m, _mm512_load_ps(static_cast<const float*>(field)));
  };
  // (The zero-masked forms with full masks: GCC 12's plain ones trip -Wmaybe-uninitialized, as
  // with Sqrt above.) Rows of four rays per 128-bit quarter q: row j of quarter q is ray 4q + j.
  auto transpose = [](__m512 x0, __m512 x1, __m512 x2, __m512 x3, __m512 rows[4]) {
    const __m512 t0 = _mm512_maskz_unpacklo_ps(0xFFFF, x0, x1),
                 t1 = _mm512_maskz_unpacklo_ps(0xFFFF, x2, x3);
    const __m512 t2 = _mm512_maskz_unpackhi_ps(0xFFFF, x0, x1),
                 t3 = _mm512_maskz_unpackhi_ps(0xFFFF, x2, x3);
    rows[0] = _mm512_maskz_shuffle_ps(0xFFFF, t0, t1, 0x44);
    rows[1] = _mm512_maskz_shuffle_ps(0xFFFF, t0, t1, 0xEE);
    rows[2] = _mm512_maskz_shuffle_ps(0xFFFF, t2, t3, 0x44);
    rows[3] = _mm512_maskz_shuffle_ps(0xFFFF, t2, t3, 0xEE);
  };
  __m512 a[4], b[4], c[4];
  transpose(take(r.org_x), take(r.org_y), take(r.org_z), take(r.tnear), a);
  transpose(take(r.dir_x), take(r.dir_y), take(r.dir_z), take(r.time), b);
  transpose(take(r.tfar), take(r.mask), take(r.id), take(r.flags), c);
  float* dst = reinterpret_cast<float*>(out + n);
  // Quarter by quarter, up to the last appended ray's group of four.
  StoreQuarter<0>(a, b, c, dst);
  if (count > 4) StoreQuarter<1>(a, b, c, dst);
  if (count > 8) StoreQuarter<2>(a, b, c, dst);
  if (count > 12) StoreQuarter<3>(a, b, c, dst);
  _mm512_storeu_si512(out_pixel + n, _mm512_maskz_compress_epi32(m, _mm512_loadu_si512(pixel)));
  return n + static_cast<size_t>(count);
}

}  // namespace internal
}  // namespace relight
