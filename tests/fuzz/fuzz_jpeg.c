/* libFuzzer target: the JPEG texture decoder (fuzz_decode8.h). */
#define FUZZ_DECODE ibpt_jpeg_decode
#include "fuzz_decode8.h"
