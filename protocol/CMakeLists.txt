# ibpt_protocol: the worker <-> daemon wire format (frames, messages, zstd
# payloads, SHA-256 scene hashes), token files, TLS over buffers.
add_library(ibpt_protocol STATIC wire.c messages.c token.c tls_buf.c)
target_link_libraries(ibpt_protocol PUBLIC ibpt_base
  PRIVATE ibpt_kernel_types PkgConfig::CJSON PkgConfig::ZSTD OpenSSL::SSL OpenSSL::Crypto m)
# ibpt_conn: the framed libuv connection (optional TLS) and the listen
# helper, for the daemon and the worker; a library of its own so that the
# client, which speaks only HTTP, links no libuv.
add_library(ibpt_conn STATIC conn.c listen.c)
target_link_libraries(ibpt_conn PUBLIC ibpt_protocol PRIVATE PkgConfig::LIBUV)
