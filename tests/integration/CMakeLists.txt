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
  relight_precompile(${name} REUSE relight_server)
  add_test(NAME integration/${name} COMMAND ${name})
  set_tests_properties(integration/${name} PROPERTIES TIMEOUT 600)
endforeach()

# The Python client (client/python) against a real relightd: a virtual environment at
# ${CMAKE_BINARY_DIR}/py-venv with PyPI grpcio + grpcio-tools + numpy, made on the first run (about
# a minute); the test is skipped (exit 77) when the package index is unreachable.
find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
  add_test(NAME integration/python_client
    COMMAND ${PROJECT_SOURCE_DIR}/client/python/tests/run_ctest.sh ${CMAKE_BINARY_DIR}/py-venv
      $<TARGET_FILE:relightd> $<TARGET_FILE:relight>)
  set_tests_properties(integration/python_client PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 900)
  if(TARGET relight-synth)
    set_tests_properties(integration/python_client PROPERTIES
      ENVIRONMENT "RELIGHT_SYNTH=$<TARGET_FILE:relight-synth>")
  endif()
endif()
# grpcurl_test skips (GTEST_SKIP) when neither grpcurl nor go is available: report it as skipped.
if(TEST integration/grpcurl_test)
  set_tests_properties(integration/grpcurl_test PROPERTIES SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]")
endif()
