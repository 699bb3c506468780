cmake_minimum_required(VERSION 3.25)
project(relight VERSION 0.1.0 LANGUAGES CXX C)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Release, Debug, RelWithDebInfo" FORCE)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")

option(RELIGHT_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(RELIGHT_WITH_SERVICE "Build the gRPC service and client (proto/, server/, client/)" ON)
option(RELIGHT_WITH_BENCH "Build the Google Benchmark programs (bench/)" ON)
option(RELIGHT_WERROR "Treat warnings as errors in project code" ON)
# Precompiled headers (core/precompiled.h, tests/support/precompiled.h, server/precompiled.h): with
# the sanitizer tree's test flags (tests/CMakeLists.txt) they cut scripts/test's build by about a
# third (the same targets built back to back, 2 vCPUs: release 299 -> 196 s, ASan 351 -> 236 s).
# With RELIGHT_PCH=OFF nothing is force-included, so a build with it off is the check that every
# file includes what it uses.
option(RELIGHT_PCH "Precompile the third-party headers most files include" ON)

if(RELIGHT_SANITIZE)
  # The sanitizer tree finds errors; its speed does not matter. -O1 keeps ASan's reports exact and
  # -g1 (line tables) is all its stack traces need. Against RelWithDebInfo's -O2 -g this nearly
  # halves the compile time (core/warp.cpp under ASan: 70 s -> 38 s on the 2-vCPU CI machine),
  # which keeps scripts/test on a fresh machine within CI's 30 minutes.
  set(CMAKE_CXX_FLAGS_RELWITHDEBINFO "-O1 -g1 -DNDEBUG")
  # float-cast-overflow is not in GCC's "undefined" group: a float-to-int conversion out of range
  # (undefined behaviour) is caught only with it.
  add_compile_options(-fsanitize=address,undefined,float-cast-overflow -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined,float-cast-overflow)
  add_link_options(-fsanitize=address,undefined,float-cast-overflow)
endif()

# Project warnings, applied per target so generated and third-party code is not affected.
add_library(relight_warnings INTERFACE)
target_compile_options(relight_warnings INTERFACE -Wall -Wextra $<$<BOOL:${RELIGHT_WERROR}>:-Werror>)

find_package(Threads REQUIRED)
find_package(embree 3 REQUIRED)
find_package(TBB REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs photo rgbd quality)
find_package(OpenEXR REQUIRED)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(absl REQUIRED CONFIG)
find_package(CGAL REQUIRED)
find_package(GTest REQUIRED)

# relight_precompile(<target> HEADER <file>) gives <target> its own precompiled header;
# relight_precompile(<target> REUSE <owner>) reuses <owner>'s. A target that reuses must compile
# with its owner's flags (same tree, same -O, -f and -m options); GCC checks that (-Winvalid-pch
# under -Werror), so a mismatch fails the build instead of silently parsing everything again.
function(relight_precompile target mode arg)
  if(NOT RELIGHT_PCH)
    return()
  endif()
  if(mode STREQUAL "HEADER")
    target_precompile_headers(${target} PRIVATE ${arg})
  elseif(mode STREQUAL "REUSE")
    target_precompile_headers(${target} REUSE_FROM ${arg})
  else()
    message(FATAL_ERROR "relight_precompile: mode is HEADER or REUSE, not ${mode}")
  endif()
endfunction()

add_subdirectory(core)

if(RELIGHT_WITH_SERVICE)
  find_package(Protobuf REQUIRED)
  find_package(gRPC REQUIRED CONFIG)
  add_subdirectory(proto)
  add_subdirectory(server)
  add_subdirectory(client)
endif()

if(RELIGHT_WITH_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()

enable_testing()
add_subdirectory(tests)
