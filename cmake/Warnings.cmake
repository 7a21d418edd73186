# Shared warning flags, set in one place. Apply with citylod_warnings(<target>).
function(citylod_warnings target)
  target_compile_options(${target} PRIVATE
    $<$<COMPILE_LANGUAGE:CXX>:-Wall -Wextra -Wshadow -Wconversion -Wno-sign-conversion>
    $<$<AND:$<COMPILE_LANGUAGE:CXX>,$<BOOL:${CITYLOD_WERROR}>>:-Werror>)
endfunction()
