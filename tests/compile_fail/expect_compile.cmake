# Runs a compiler command (the arguments after "--") and checks its outcome:
#   cmake -DEXPECT=success -P expect_compile.cmake -- <compiler> <args>...
#   cmake -DEXPECT=error "-DERROR_REGEX=<regex>" -P expect_compile.cmake -- ...
# "error" passes only if the compilation fails with a message matching
# ERROR_REGEX, so that an unrelated error (a missing header, a typo) fails the
# test instead of passing it.
set(command)
set(after_separator FALSE)
math(EXPR last "${CMAKE_ARGC} - 1")
foreach(i RANGE ${last})
  if(after_separator)
    list(APPEND command "${CMAKE_ARGV${i}}")
  elseif(CMAKE_ARGV${i} STREQUAL "--")
    set(after_separator TRUE)
  endif()
endforeach()
if(NOT command)
  message(FATAL_ERROR "expect_compile.cmake: no compiler command after --")
endif()

set(ENV{LC_ALL} C)  # plain quotes in the messages
execute_process(COMMAND ${command} RESULT_VARIABLE status OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(EXPECT STREQUAL "success")
  if(NOT status EQUAL 0)
    message(FATAL_ERROR "expected to compile, but the compiler failed (${status}):\n${out}")
  endif()
elseif(EXPECT STREQUAL "error")
  if(status EQUAL 0)
    message(FATAL_ERROR "expected a compile error matching '${ERROR_REGEX}', but it compiled")
  endif()
  if(NOT out MATCHES "${ERROR_REGEX}")
    message(FATAL_ERROR "the compiler failed, but not with an error matching '${ERROR_REGEX}':\n${out}")
  endif()
  message(STATUS "failed to compile as expected: ${CMAKE_MATCH_0}")
else()
  message(FATAL_ERROR "expect_compile.cmake: EXPECT must be success or error, not '${EXPECT}'")
endif()
