# Integration tests of relightd + clients: each *_test.cpp starts relightd as a real process (port
# 0) and drives it over gRPC and with the `relight` CLI. relight_server is linked only for its
# wire helpers (checksums, proto conversion), never to run a server in-process.
file(GLOB _tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
foreach(src IN LISTS _tests)
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE relight_core relight_server relight_proto GTest::gtest_main
    relight_warnings)
  target_compile_definitions(${name} PRIVATE
    RELIGHTD_PATH="$<TARGET_FILE:relightd>" RELIGHT_CLIENT_PATH="$<TARGET_FILE:relight>")
  add_dependencies(${name} relightd relight)
  add_test(NAME integration/${name} COMMAND ${name})
  set_tests_properties(integration/${name} PROPERTIES TIMEOUT 600)
endforeach()
