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

}  // namespace internal
}  // namespace relight
