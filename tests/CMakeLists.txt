# One executable per test file, named after it: tests/core/warp_test.cpp -> warp_test.
include(GoogleTest)

# relight_add_test_dir(<dir> [PCH <owner>] [LIBS <lib>...]): every <dir>/*_test.cpp, linked with
# relight_core, GoogleTest's main and LIBS (default relight_test_support), reusing <owner>'s
# precompiled header (default relight_test_support's).
function(relight_add_test_dir dir)
  cmake_parse_arguments(PARSE_ARGV 1 arg "" "PCH" "LIBS")
  if(NOT arg_PCH)
    set(arg_PCH relight_test_support)
  endif()
  if(NOT arg_LIBS)
    set(arg_LIBS relight_test_support)
  endif()
  file(GLOB _tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*_test.cpp)
  foreach(src IN LISTS _tests)
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE relight_core ${arg_LIBS} GTest::gtest_main relight_warnings)
    relight_precompile(${name} REUSE ${arg_PCH})
    add_test(NAME ${dir}/${name} COMMAND ${name})
    set_tests_properties(${dir}/${name} PROPERTIES TIMEOUT 600)
  endforeach()
endfunction()

file(GLOB _support CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/support/*.cpp)
list(FILTER _support EXCLUDE REGEX "_test\\.cpp$")  # the support code's own tests (below)
add_library(relight_test_support STATIC ${_support})
target_link_libraries(relight_test_support PUBLIC relight_core GTest::gtest relight_warnings)
if(RELIGHT_SANITIZE)
  # The test code (not the code under test: relight_core keeps every check) is built without
  # UBSan's null and alignment checks. Together they instrument every pointer and reference use,
  # which made test files the slowest part of the sanitizer tree (tests/core/warp_test.cpp: 69 s
  # with them, 43 s without, on the 2-vCPU CI machine). ASan still stops on any null dereference
  # (SEGV) and any out-of-bounds or freed access in test code. -O0 instead would halve the build
  # but made the suite 3.5x slower to run (the linker keeps the tests' -O0 copies of inline code).
  target_compile_options(relight_test_support PUBLIC -fno-sanitize=null,alignment)
endif()
relight_precompile(relight_test_support HEADER ${CMAKE_CURRENT_SOURCE_DIR}/support/precompiled.h)

relight_add_test_dir(core)
relight_add_test_dir(stability)
relight_add_test_dir(support)
if(RELIGHT_WITH_SERVICE)
  # Unit tests of server/ (tests/server/convert_test.cpp for server/convert.cpp), in-process.
  relight_add_test_dir(server PCH relight_server LIBS relight_server relight_proto)
  add_subdirectory(integration)
endif()
