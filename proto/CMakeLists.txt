# relight_proto: C++ messages and gRPC stubs generated from relight/v1/relight.proto.
# Generated code is compiled without the project's -Werror (relight_warnings is not linked).
set(_proto_src ${CMAKE_CURRENT_SOURCE_DIR}/relight/v1/relight.proto)
set(_gen_dir ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(_gen
  ${_gen_dir}/relight/v1/relight.pb.cc ${_gen_dir}/relight/v1/relight.pb.h
  ${_gen_dir}/relight/v1/relight.grpc.pb.cc ${_gen_dir}/relight/v1/relight.grpc.pb.h)
add_custom_command(
  OUTPUT ${_gen}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${_gen_dir}
  COMMAND protobuf::protoc
    --proto_path=${CMAKE_CURRENT_SOURCE_DIR}
    --cpp_out=${_gen_dir}
    --grpc_out=${_gen_dir}
    --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
    ${_proto_src}
  DEPENDS ${_proto_src} protobuf::protoc gRPC::grpc_cpp_plugin
  COMMENT "protoc relight/v1/relight.proto"
  VERBATIM)

add_library(relight_proto STATIC ${_gen})
target_include_directories(relight_proto SYSTEM PUBLIC ${_gen_dir} ${Protobuf_INCLUDE_DIRS})
target_link_libraries(relight_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
# The .proto itself, for tools that want it (grpcurl -proto, the Python client's generator).
set(RELIGHT_PROTO_DIR ${CMAKE_CURRENT_SOURCE_DIR} CACHE INTERNAL "relight .proto root")
