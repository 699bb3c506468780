# One executable per test file, named after it: tests/core/warp_test.cpp -> warp_test.
include(GoogleTest)

function(relight_add_test_dir dir)
  file(GLOB _tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*_test.cpp)
  foreach(src IN LISTS _tests)
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE relight_core relight_test_support GTest::gtest_main relight_warnings ${ARGN})
    add_test(NAME ${dir}/${name} COMMAND ${name})
    set_tests_properties(${dir}/${name} PROPERTIES TIMEOUT 600)
  endforeach()
endfunction()

file(GLOB _support CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/support/*.cpp)
add_library(relight_test_support STATIC ${_support})
target_link_libraries(relight_test_support PUBLIC relight_core GTest::gtest relight_warnings)

relight_add_test_dir(core)
relight_add_test_dir(stability)
if(RELIGHT_WITH_SERVICE)
  add_subdirectory(integration)
endif()
