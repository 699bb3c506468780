# relight_server: the service implementation (everything but main), linked by relightd and by the
# integration tests. relightd: the daemon.
find_package(OpenSSL REQUIRED)
file(GLOB _server_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM _server_sources ${CMAKE_CURRENT_SOURCE_DIR}/relightd_main.cpp)
add_library(relight_server STATIC ${_server_sources})
target_include_directories(relight_server PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(relight_server
  PUBLIC relight_core relight_proto gRPC::grpc++ gRPC::grpc++_reflection absl::status absl::strings
  PRIVATE OpenSSL::Crypto Threads::Threads relight_warnings)
relight_precompile(relight_server HEADER ${CMAKE_CURRENT_SOURCE_DIR}/precompiled.h)

add_executable(relightd relightd_main.cpp)
target_link_libraries(relightd PRIVATE relight_server relight_warnings)
relight_precompile(relightd REUSE relight_server)
