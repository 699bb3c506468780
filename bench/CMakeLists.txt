# One Google Benchmark program per file: bench/visibility_bench.cpp -> visibility_bench.
# Benchmarks write their tables to docs/results/ (see scripts/report).
file(GLOB _benches CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
# service_bench drives a real relightd: only with the service, linked with its wire helpers.
if(NOT TARGET relight_server)
  list(FILTER _benches EXCLUDE REGEX "service_bench\\.cpp$")
endif()
file(GLOB _bench_support CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/support/*.cpp)
if(_bench_support)
  add_library(relight_bench_support STATIC ${_bench_support})
  target_link_libraries(relight_bench_support PUBLIC relight_core relight_warnings)
endif()
foreach(src IN LISTS _benches)
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE relight_core benchmark::benchmark relight_warnings
    $<$<BOOL:${_bench_support}>:relight_bench_support> TBB::tbb embree)
  if(NOT name STREQUAL "service_bench")
    relight_precompile(${name} REUSE relight_core)
  endif()
endforeach()
if(TARGET service_bench)
  target_link_libraries(service_bench PRIVATE relight_server relight_proto GTest::gtest)
  target_compile_definitions(service_bench PRIVATE
    RELIGHTD_PATH="$<TARGET_FILE:relightd>" RELIGHT_CLIENT_PATH="$<TARGET_FILE:relight>")
  add_dependencies(service_bench relightd relight)
  relight_precompile(service_bench REUSE relight_server)
endif()
