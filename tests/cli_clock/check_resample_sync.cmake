# CLI tests of `presentpostures resample` and `presentpostures sync`:
#   cmake -DPROGRAM=path/to/presentpostures -DWORK=scratch/dir -P check_resample_sync.cmake
# Writes small inputs into WORK, runs the program on good and malformed ones
# and checks exit status, stdout and stderr.
file(REMOVE_RECURSE "${WORK}")
file(MAKE_DIRECTORY "${WORK}")

set(failures 0)
function(expect name rc_expected)
  cmake_parse_arguments(E "" "STDOUT;STDERR;NOT_STDOUT" "ARGS" ${ARGN})
  execute_process(COMMAND "${PROGRAM}" ${E_ARGS} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  set(problem "")
  if(NOT rc STREQUAL "${rc_expected}")
    set(problem "exit ${rc}, expected ${rc_expected}")
  elseif(DEFINED E_STDOUT AND NOT out MATCHES "${E_STDOUT}")
    set(problem "stdout does not match '${E_STDOUT}'")
  elseif(DEFINED E_NOT_STDOUT AND out MATCHES "${E_NOT_STDOUT}")
    set(problem "stdout matches '${E_NOT_STDOUT}'")
  elseif(DEFINED E_STDERR AND NOT err MATCHES "${E_STDERR}")
    set(problem "stderr does not match '${E_STDERR}'")
  endif()
  if(rc_expected STREQUAL "2")
    # Exactly one line on stderr, nothing on stdout.
    string(REGEX MATCHALL "\n" newlines "${err}")
    list(LENGTH newlines lines)
    if(NOT problem AND (NOT lines EQUAL 1 OR NOT out STREQUAL ""))
      set(problem "expected one stderr line and no stdout")
    endif()
  endif()
  if(problem)
    message(SEND_ERROR "${name}: ${problem}\n  args: ${E_ARGS}\n  stdout:\n${out}\n  stderr:\n${err}")
  else()
    message(STATUS "ok: ${name}")
  endif()
  set(last_stdout "${out}" PARENT_SCOPE)
endfunction()

# --- resample -------------------------------------------------------------
# 0 .. 90 degrees about z over 20 ms; the 10 ms sample is given with the
# other sign (the output must stay on one hemisphere).
file(WRITE "${WORK}/good.csv" "t_ms,w,x,y,z\n0,1,0,0,0\n10,-0.92387953251128674,0,0,-0.38268343236508978\n20,0.70710678118654757,0,0,0.70710678118654757\n")
expect("resample: frames at S + k*F within the samples" 0 ARGS resample "${WORK}/good.csv" --frame-ms 5
       STDOUT "^t_ms,w,x,y,z\n0,1,0,0,0\n5,0.98078528040323[0-9]*,0,0,0.19509032201612[0-9]*\n10,0.92387953251128[0-9]*,0,0,0.38268343236508[0-9]*\n15,[0-9.e-]+,0,0,0.5555702330196[0-9]*\n20,0.70710678118654[0-9]*,0,0,0.70710678118654[0-9]*\n$")
set(good_stdout "${last_stdout}")
expect("resample: --start-ms shifts the grid, frames stay within the samples" 0
       ARGS resample "${WORK}/good.csv" --frame-ms 5 --start-ms -3
       STDOUT "^t_ms,w,x,y,z\n2,[^\n]+\n7,[^\n]+\n12,[^\n]+\n17,[^\n]+\n$")
expect("resample: exact decimal frame times" 0 ARGS resample "${WORK}/good.csv" --frame-ms 6.666667
       STDOUT "\n6.666667,[^\n]+\n13.333334,[^\n]+\n$")
file(WRITE "${WORK}/gap.csv" "t_ms,w,x,y,z\n0,1,0,0,0\n10,1,0,0,0\n40,0,1,0,0\n")
expect("resample: --max-gap-ms marks frames nan" 0 ARGS resample "${WORK}/gap.csv" --frame-ms 5 --max-gap-ms 15
       STDOUT "\n5,1,0,0,0\n10,1,0,0,0\n15,nan,nan,nan,nan\n20,nan,nan,nan,nan\n25,nan,nan,nan,nan\n30,nan,nan,nan,nan\n35,nan,nan,nan,nan\n40,")
expect("resample: without --max-gap-ms every gap is interpolated" 0 ARGS resample "${WORK}/gap.csv" --frame-ms 5
       NOT_STDOUT "nan")
expect("resample: -o writes the file, nothing on stdout" 0 ARGS resample "${WORK}/good.csv" --frame-ms 5 -o "${WORK}/out.csv"
       STDOUT "^$")
file(READ "${WORK}/out.csv" written)
if(NOT written STREQUAL good_stdout)
  message(SEND_ERROR "resample -o: file differs from stdout output")
endif()
expect("resample: the kernel that ran is named on stderr" 0 ARGS resample "${WORK}/good.csv" --frame-ms 5
       STDERR "^presentpostures resample: slerp kernel (portable|avx2|avx512)\n$")
expect("resample: --kernel portable gives the same frames within rounding" 0
       ARGS resample "${WORK}/good.csv" --frame-ms 5 --kernel portable
       STDOUT "^t_ms,w,x,y,z\n0,1,0,0,0\n5,0.98078528040323[0-9]*,0,0,0.19509032201612[0-9]*\n"
       STDERR "slerp kernel portable\n$")
expect("resample: unknown --kernel" 2 ARGS resample "${WORK}/good.csv" --frame-ms 5 --kernel sse9
       STDERR "--kernel: 'sse9' is not portable, avx2 or avx512")
file(WRITE "${WORK}/header_only.csv" "t_ms,w,x,y,z\n")
expect("resample: no samples, no frames" 0 ARGS resample "${WORK}/header_only.csv" --frame-ms 5 STDOUT "^t_ms,w,x,y,z\n$")

file(WRITE "${WORK}/no_header.csv" "0,1,0,0,0\n10,1,0,0,0\n")
expect("resample: missing header" 2 ARGS resample "${WORK}/no_header.csv" --frame-ms 5 STDERR "no_header.csv:1: expected header")
file(WRITE "${WORK}/empty.csv" "")
expect("resample: empty file" 2 ARGS resample "${WORK}/empty.csv" --frame-ms 5 STDERR "empty.csv:1: missing header")
file(WRITE "${WORK}/not_number.csv" "t_ms,w,x,y,z\n0,1,0,0,0\n10,1,zero,0,0\n")
expect("resample: not a number" 2 ARGS resample "${WORK}/not_number.csv" --frame-ms 5 STDERR "not_number.csv:3:3: not a number")
file(WRITE "${WORK}/bad_time.csv" "t_ms,w,x,y,z\n0,1,0,0,0\n1e3,1,0,0,0\n")
expect("resample: time not decimal ms" 2 ARGS resample "${WORK}/bad_time.csv" --frame-ms 5 STDERR "bad_time.csv:3:1: not a decimal")
file(WRITE "${WORK}/columns.csv" "t_ms,w,x,y,z\n0,1,0,0,0\n10,1,0,0\n")
expect("resample: too few columns" 2 ARGS resample "${WORK}/columns.csv" --frame-ms 5 STDERR "columns.csv:3: expected 5 columns, got 4")
file(WRITE "${WORK}/zero.csv" "t_ms,w,x,y,z\n0,1,0,0,0\n10,0,0,0,0\n")
expect("resample: zero quaternion" 2 ARGS resample "${WORK}/zero.csv" --frame-ms 5 STDERR "zero.csv:3: zero quaternion")
file(WRITE "${WORK}/nan.csv" "t_ms,w,x,y,z\n0,1,0,0,0\n10,nan,nan,nan,nan\n20,1,0,0,0\n")
expect("resample: NaN quaternion" 2 ARGS resample "${WORK}/nan.csv" --frame-ms 5 STDERR "nan.csv:3: NaN")
file(WRITE "${WORK}/unsorted.csv" "t_ms,w,x,y,z\n0,1,0,0,0\n20,1,0,0,0\n10,1,0,0,0\n")
expect("resample: unsorted" 2 ARGS resample "${WORK}/unsorted.csv" --frame-ms 5 STDERR "unsorted.csv:4: time 10 ms is earlier")
file(WRITE "${WORK}/duplicate.csv" "t_ms,w,x,y,z\n0,1,0,0,0\n10,1,0,0,0\n10,1,0,0,0\n")
expect("resample: duplicate time" 2 ARGS resample "${WORK}/duplicate.csv" --frame-ms 5 STDERR "duplicate.csv:4: duplicate time 10 ms")
expect("resample: missing file" 2 ARGS resample "${WORK}/missing.csv" --frame-ms 5 STDERR "missing.csv: cannot open")
expect("resample: zero frame time" 2 ARGS resample "${WORK}/good.csv" --frame-ms 0 STDERR "frame-ms must be positive")
expect("resample: bad frame time" 2 ARGS resample "${WORK}/good.csv" --frame-ms abc STDERR "--frame-ms: not a decimal")
expect("resample: --frame-ms required" 2 ARGS resample "${WORK}/good.csv")
expect("resample: bad input leaves no output file" 2 ARGS resample "${WORK}/unsorted.csv" --frame-ms 5 -o "${WORK}/never.csv")
if(EXISTS "${WORK}/never.csv" OR EXISTS "${WORK}/never.csv.tmp-presentpostures")
  message(SEND_ERROR "resample: an output file was created for bad input")
endif()

# --- sync ------------------------------------------------------------------
# Two segments: the sensor restarts (timestamps jump back from 3020 to 0)
# at packet 4; packet 2 is reordered, packet 3 a duplicate.
file(WRITE "${WORK}/packets.csv" "receive_ms,timestamp_ms\n4005,3000\n4027,3020\n4046,3010\n4030,3020\n5003,0\n5024,20\n5043,40\n")
expect("sync: one JSON object with start_ms and segments" 0 ARGS sync "${WORK}/packets.csv"
       STDOUT "^{\"segments\":\\[{\"first_packet\":0,\"offset_ms\":1005(\\.0)?,\"packets\":4,\"skew_ppm\":0(\\.0)?},{\"first_packet\":4,\"offset_ms\":5003(\\.0)?,\"packets\":3,\"skew_ppm\":0(\\.0)?}\\],\"start_ms\":1005(\\.0)?}\n$")
expect("sync: --model offset" 0 ARGS sync "${WORK}/packets.csv" --model offset
       STDOUT "\"offset_ms\":1005(\\.0)?,\"packets\":4,\"skew_ppm\":0")
# 30 s of packets from a clock running 100 ppm slow: the skew model finds it.
set(rows "receive_ms,timestamp_ms\n")
foreach(i RANGE 0 300)
  math(EXPR timestamp "${i} * 100")
  math(EXPR receive_us "1000000 + ${i} * 100010 + (${i} * 7 % 5) * 1000")
  math(EXPR whole "${receive_us} / 1000")
  math(EXPR fraction "${receive_us} % 1000")
  string(LENGTH "${fraction}" digits)
  if(digits EQUAL 1)
    set(fraction "00${fraction}")
  elseif(digits EQUAL 2)
    set(fraction "0${fraction}")
  endif()
  string(APPEND rows "${whole}.${fraction},${timestamp}\n")
endforeach()
file(WRITE "${WORK}/skewed.csv" "${rows}")
expect("sync: skew model" 0 ARGS sync "${WORK}/skewed.csv" STDOUT "\"skew_ppm\":(99\\.99|100\\.0)")
expect("sync: offset model has zero skew" 0 ARGS sync "${WORK}/skewed.csv" --model offset STDOUT "\"skew_ppm\":0(\\.0)?}")
file(WRITE "${WORK}/packets_header.csv" "receive,timestamp\n1,2\n")
expect("sync: wrong header" 2 ARGS sync "${WORK}/packets_header.csv" STDERR "packets_header.csv:1: expected header 'receive_ms,timestamp_ms'")
file(WRITE "${WORK}/packets_bad.csv" "receive_ms,timestamp_ms\n1005,0\n1027,x\n")
expect("sync: not a number" 2 ARGS sync "${WORK}/packets_bad.csv" STDERR "packets_bad.csv:3:2: not a decimal")
file(WRITE "${WORK}/packets_short.csv" "receive_ms,timestamp_ms\n1005\n")
expect("sync: too few columns" 2 ARGS sync "${WORK}/packets_short.csv" STDERR "packets_short.csv:2: expected 2 columns")
expect("sync: unknown model" 2 ARGS sync "${WORK}/packets.csv" --model linear)
file(WRITE "${WORK}/packets_empty.csv" "receive_ms,timestamp_ms\n")
expect("sync: no packets" 0 ARGS sync "${WORK}/packets_empty.csv" STDOUT "^{\"segments\":\\[\\],\"start_ms\":null}\n$")
