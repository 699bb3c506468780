// Frame encoding cost (issue 6: a viewer's frame rate is render + encode): EncodeImage of one
// 512^2 linear frame (smooth shading with noise, values in [0, 1.5], some clip). RAW is the tone
// map alone (exposure + sRGB to 8 bits); JPEG and PNG add OpenCV's encoders. Wall time.
//
//   encode_bench [--benchmark_repetitions=5 ...]
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>

#include "core/image_io.h"

namespace relight {
namespace {

cv::Mat3f TestFrame(int size) {
  cv::Mat3f f(size, size);
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> noise(-0.02f, 0.02f);
  for (int v = 0; v < size; ++v)
    for (int u = 0; u < size; ++u) {
      const float x = static_cast<float>(u) / size, y = static_cast<float>(v) / size;
      const float base = 0.75f + 0.75f * std::sin(6.0f * x) * std::cos(4.0f * y);
      f(v, u) = cv::Vec3f(base + noise(rng), 0.8f * base + noise(rng), 0.5f * x + noise(rng));
    }
  return f;
}

void BM_Encode(benchmark::State& state, ImageEncoding encoding) {
  const cv::Mat3f frame = TestFrame(static_cast<int>(state.range(0)));
  size_t bytes = 0;
  for (auto _ : state) {
    StatusOr<std::string> out = EncodeImage(frame, encoding, 0.0f, 90);
    if (!out.ok()) {
      state.SkipWithError(std::string(out.status().message()).c_str());
      return;
    }
    bytes = out->size();
    benchmark::DoNotOptimize(out->data());
  }
  state.counters["bytes"] = static_cast<double>(bytes);
}
BENCHMARK_CAPTURE(BM_Encode, jpeg90, ImageEncoding::kJpeg)
    ->Arg(512)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_Encode, png, ImageEncoding::kPng)
    ->Arg(512)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_Encode, raw, ImageEncoding::kRaw)
    ->Arg(512)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace relight

BENCHMARK_MAIN();
