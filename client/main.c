/*
 * ibpt: the command-line client of the render farm (see `ibpt --help`
 * and docs/http-api.md). Everything but libcurl's global state lives in
 * the ibpt_client library.
 */
#include <stdio.h>

#include "ibpt/client.h"

int main(int argc, char **argv) {
  if (ibpt_http_global_init() != 0) {
    fprintf(stderr, "ibpt: cannot initialise libcurl\n");
    return 1;
  }
  int rc = ibpt_client_run(argc, argv, stdout, stderr);
  ibpt_http_global_cleanup();
  return rc;
}
