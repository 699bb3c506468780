// Internal to core/shadow_packet*.cpp: the one definition of GeneratePacket's arithmetic, written
// over a SIMD traits class S (S::V: S::kWidth floats; S::M: a lane mask) and instantiated once per
// instruction set. Each includer puts it in its own anonymous namespace, so the two builds never
// meet at link time.
//
// S provides: Zero, Set(float), Load(const float*), Add, Sub, Mul, Div, Sqrt, Neg (sign flip),
// Abs (sign cleared),
// Gt (ordered >), Ngt (not >, true for NaN), None (empty mask), And, AndNot(a, b) = ~a & b,
// Or, Occupied(const int32_t*) (lanes with pixel >= 0), Enabled(const int32_t*) (lanes = -1),
// Keep(M, V) (V in the mask's lanes, +0 elsewhere), Store(float*, V), StoreInt(uint32_t*, int),
// StoreMask(int32_t*, M) (-1 / 0 per lane) and Bits(M) (bit i = lane i).

template <class S>
inline typename S::V Dot3(typename S::V ax, typename S::V ay, typename S::V az, typename S::V bx,
                          typename S::V by, typename S::V bz) {
  return S::Add(S::Add(S::Mul(ax, bx), S::Mul(ay, by)), S::Mul(az, bz));
}

template <class S>
PacketOutcome GenerateLanes(const PointLikeConsts& k, const PointPacket16& in,
                            const int32_t* enable, ShadowPacket16* out, int32_t* valid) {
  using V = typename S::V;
  using M = typename S::M;
  PacketOutcome o;
  const V zero = S::Zero();
  const V lx = S::Set(k.lx), ly = S::Set(k.ly), lz = S::Set(k.lz);
  const V factor = S::Set(k.factor), max_error = S::Set(k.max_error), gamma8 = S::Set(k.gamma8);
  for (int g = 0; g < 16; g += S::kWidth) {
    M on = S::Occupied(in.pixel + g);
    if (enable != nullptr) on = S::And(on, S::Enabled(enable + g));
    const V px = S::Load(in.px + g), py = S::Load(in.py + g), pz = S::Load(in.pz + g);
    const V nx = S::Load(in.nx + g), ny = S::Load(in.ny + g), nz = S::Load(in.nz + g);
    // (wx, wy, wz): toward the light, unit for directional lights, the unnormalised p -> light
    // vector otherwise; the facing and cone tests need only its sign and angle, so they compare
    // n . d > 0 and -axis . d > cos_outer |d| (no division; the same decisions as with the unit
    // vector but within float rounding of n . wi = 0 or of the cone's edge).
    V wx, wy, wz;
    M range_m = S::None(), at_m = S::None(), cone_m = S::None();
    if (k.directional) {
      wx = S::Set(k.tx), wy = S::Set(k.ty), wz = S::Set(k.tz);
    } else {
      wx = S::Sub(lx, px), wy = S::Sub(ly, py), wz = S::Sub(lz, pz);
      const V r2 = Dot3<S>(wx, wy, wz, wx, wy, wz);
      at_m = S::Ngt(r2, zero);  // at the light: no direction, no irradiance
      // The distance only where a test reads it: no float exceeds an infinite range (NaN > inf
      // is false as well), so a light without range or cone skips the square root exactly.
      if (k.spot || k.range < __builtin_inff()) {
        const V dist = S::Sqrt(r2);
        range_m = S::Gt(dist, S::Set(k.range));
        if (k.spot)
          cone_m = S::Ngt(S::Neg(Dot3<S>(S::Set(k.ax), S::Set(k.ay), S::Set(k.az), wx, wy, wz)),
                          S::Mul(S::Set(k.cos_outer), dist));
      }
    }
    const M facing_m = S::Ngt(Dot3<S>(nx, ny, nz, wx, wy, wz), zero);
    // SpawnShadowRay: origin moved by `offset` along the normal (toward the light), tnear =
    // offset, the ray stops short of the light by offset + the light point's float error.
    // The float part as VisibilitySurface computed it before (and FloatErrorBound, in float):
    // gamma(8) * ((|px| + |py|) + |pz|).
    const V float_error = S::Mul(gamma8, S::Add(S::Add(S::Abs(px), S::Abs(py)), S::Abs(pz)));
    const V offset =
        S::Add(S::Add(S::Mul(factor, S::Load(in.footprint + g)), max_error), float_error);
    const V ox = S::Add(px, S::Mul(offset, nx));
    const V oy = S::Add(py, S::Mul(offset, ny));
    const V oz = S::Add(pz, S::Mul(offset, nz));
    V dirx = wx, diry = wy, dirz = wz;  // directional: the unit direction
    V tfar = S::Set(__builtin_inff());
    M lit_m = S::None();
    if (!k.directional) {
      const V ex = S::Sub(lx, ox), ey = S::Sub(ly, oy), ez = S::Sub(lz, oz);
      const V len = S::Sqrt(Dot3<S>(ex, ey, ez, ex, ey, ez));
      const V stop = S::Add(offset, S::Set(k.light_error));
      lit_m = S::Ngt(len, S::Add(offset, stop));
      const V inv = S::Div(S::Set(1.0f), len);
      dirx = S::Mul(ex, inv), diry = S::Mul(ey, inv), dirz = S::Mul(ez, inv);
      tfar = S::Sub(len, stop);
    }
    // The scalar decision order: range, at the light, cone, facing, light within the bound.
    M rest = on;
    const M range_out = S::And(rest, range_m);
    rest = S::AndNot(range_m, rest);
    M facing_out = S::And(rest, at_m);
    rest = S::AndNot(at_m, rest);
    const M cone_out = S::And(rest, cone_m);
    rest = S::AndNot(cone_m, rest);
    facing_out = S::Or(facing_out, S::And(rest, facing_m));
    rest = S::AndNot(facing_m, rest);
    const M lit_out = S::And(rest, lit_m);
    const M trace = S::AndNot(lit_m, rest);
    // Lanes without a ray hold zeros (never NaN from the at-light division).
    S::Store(out->org_x + g, S::Keep(trace, ox));
    S::Store(out->org_y + g, S::Keep(trace, oy));
    S::Store(out->org_z + g, S::Keep(trace, oz));
    S::Store(out->tnear + g, S::Keep(trace, offset));
    S::Store(out->dir_x + g, S::Keep(trace, dirx));
    S::Store(out->dir_y + g, S::Keep(trace, diry));
    S::Store(out->dir_z + g, S::Keep(trace, dirz));
    S::Store(out->time + g, zero);
    S::Store(out->tfar + g, S::Keep(trace, tfar));
    S::StoreInt(out->mask + g, -1);
    S::StoreInt(out->id + g, 0);
    S::StoreInt(out->flags + g, 0);
    S::StoreMask(valid + g, trace);
    o.trace |= S::Bits(trace) << g;
    o.lit |= S::Bits(lit_out) << g;
    o.range |= S::Bits(range_out) << g;
    o.cone |= S::Bits(cone_out) << g;
    o.facing |= S::Bits(facing_out) << g;
  }
  return o;
}
