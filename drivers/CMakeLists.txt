add_executable(collide collide.cpp)
target_link_libraries(collide PRIVATE dem tomlplusplus::tomlplusplus CLI11::CLI11)
