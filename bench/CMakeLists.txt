# One Google Benchmark program per file: bench/visibility_bench.cpp -> visibility_bench.
# Benchmarks write their tables to docs/results/ (see scripts/report).
file(GLOB _benches CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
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
endforeach()
