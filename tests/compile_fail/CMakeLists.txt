# Compile-fail tests: code that must not compile, checked by compiling it with
# the project's compiler and the library's include directories (ctest runs
# the compiler with -fsyntax-only; see expect_compile.cmake). Each case has a
# control, the same file without the offending line, which must compile.

set(REVDMP_COMPILE_FAIL_DIR ${CMAKE_CURRENT_SOURCE_DIR})
# The include directories of revdmp::core and of what it links (Eigen,
# nlohmann_json), from the target as a build would use them.
set(REVDMP_COMPILE_FAIL_FLAGS
    -fsyntax-only -std=c++17
    "-I$<JOIN:$<TARGET_PROPERTY:revdmp_core,INTERFACE_INCLUDE_DIRECTORIES>,$<SEMICOLON>-I>")

# revdmp_compile_fail(NAME SOURCE ERROR_REGEX DEFINES...): two tests,
# compile_fail.NAME (with REVDMP_FROM_TEMPORARY: must fail with ERROR_REGEX)
# and compile_fail.NAME.control (without: must compile).
function(revdmp_compile_fail name source regex)
  set(defines)
  foreach(d ${ARGN})
    list(APPEND defines -D${d})
  endforeach()
  set(compile ${CMAKE_CXX_COMPILER} ${REVDMP_COMPILE_FAIL_FLAGS} ${defines}
              ${REVDMP_COMPILE_FAIL_DIR}/${source})
  add_test(NAME compile_fail.${name}
           COMMAND ${CMAKE_COMMAND} -DEXPECT=error "-DERROR_REGEX=${regex}"
                   -P ${REVDMP_COMPILE_FAIL_DIR}/expect_compile.cmake -- ${compile} -DREVDMP_FROM_TEMPORARY
           COMMAND_EXPAND_LISTS)
  add_test(NAME compile_fail.${name}.control
           COMMAND ${CMAKE_COMMAND} -DEXPECT=success
                   -P ${REVDMP_COMPILE_FAIL_DIR}/expect_compile.cmake -- ${compile}
           COMMAND_EXPAND_LISTS)
endfunction()

# A system made from a temporary model: GCC says "use of deleted function
# 'revdmp::RdmpSystem::RdmpSystem(const revdmp::RdmpModel&&)'", clang "call to
# deleted constructor of 'revdmp::RdmpSystem'".
foreach(model Rdmp Dmp SdDmp)
  revdmp_compile_fail(${model}System_from_temporary system_from_temporary.cpp
    "(use of deleted function|call to deleted constructor of) '(revdmp::)?${model}System"
    SYSTEM=${model}System LEARN=Learn${model} OPTIONS=${model}Options)
endforeach()
