/*
 * The listen helper (include/ibpt/protocol.h): bind, listen and read back
 * the port the system chose, for the daemon's HTTP and worker ports and the
 * worker's --metrics port.
 */
#include <stdio.h>
#include <uv.h>

#include "ibpt/protocol.h"

int ibpt_listen(uv_loop_t *loop, uv_tcp_t *server, const char *host, int port, int backlog,
                void (*on_connection)(uv_stream_t *server, int status), char *addr, size_t addr_cap,
                const char *what, ibpt_diag_t *diag) {
  int rc = uv_tcp_init(loop, server);
  if (rc != 0) return ibpt_diag_set(diag, IBPT_EIO, "%s: %s", what, uv_strerror(rc));
  struct sockaddr_storage sa;
  if (port < 0 || port > 65535 ||
      (uv_ip4_addr(host, port, (struct sockaddr_in *)&sa) != 0 &&
       uv_ip6_addr(host, port, (struct sockaddr_in6 *)&sa) != 0))
    return ibpt_diag_set(diag, IBPT_EINVAL, "%s: bad address %s (a numeric IPv4 or IPv6 address)", what, host);
  rc = uv_tcp_bind(server, (struct sockaddr *)&sa, 0);
  if (rc == 0) rc = uv_listen((uv_stream_t *)server, backlog, on_connection);
  if (rc != 0)
    return ibpt_diag_set(diag, IBPT_EIO, "%s: cannot listen on %s:%d: %s", what, host, port, uv_strerror(rc));
  struct sockaddr_storage bound;
  int len = sizeof(bound);
  rc = uv_tcp_getsockname(server, (struct sockaddr *)&bound, &len);
  if (rc != 0) return ibpt_diag_set(diag, IBPT_EIO, "%s: %s", what, uv_strerror(rc));
  int p = bound.ss_family == AF_INET ? ntohs(((struct sockaddr_in *)&bound)->sin_port)
                                     : ntohs(((struct sockaddr_in6 *)&bound)->sin6_port);
  int n = snprintf(addr, addr_cap, "%s:%d", host, p);
  if (n < 0 || (size_t)n >= addr_cap)
    return ibpt_diag_set(diag, IBPT_EINVAL, "%s: address %s too long", what, host);
  return 0;
}
