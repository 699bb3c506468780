// The precompiled header of relight_core and of every target that reuses it (CMake
// target_precompile_headers; RELIGHT_PCH=OFF turns it off). It lists only third-party and standard
// headers that most files of core/ include: parsing each of Eigen, OpenCV, TBB and Abseil costs
// about 3 s per file on the 2-vCPU CI machine (tests/core/warp_test.cpp, release: 31.6 s without,
// 24.4 s with it).
//
// Nothing here replaces an #include: every file still includes what it uses, and a build with
// -DRELIGHT_PCH=OFF checks that it does.
#pragma once

#include <absl/status/status.h>
#include <absl/status/statusor.h>
#include <absl/strings/str_cat.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <opencv2/core.hpp>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>
