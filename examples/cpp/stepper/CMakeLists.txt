# The C++ example of the README, built against an installed revdmp:
#   cmake -S examples/cpp/stepper -B build-example -DCMAKE_PREFIX_PATH=<prefix>
#   cmake --build build-example && build-example/stepper data/pick_place.csv
# (scripts/test_install.sh does this against a temporary prefix.)
cmake_minimum_required(VERSION 3.21)
project(revdmp_stepper_example LANGUAGES CXX)

find_package(revdmp REQUIRED)

add_executable(stepper main.cpp)
target_compile_features(stepper PRIVATE cxx_std_17)
target_link_libraries(stepper PRIVATE revdmp::revdmp)
