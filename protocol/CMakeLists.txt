# ibpt_protocol: the worker <-> daemon wire format (frames, messages, zstd
# payloads, SHA-256 scene hashes), token files, TLS over buffers.
add_library(ibpt_protocol STATIC wire.c messages.c token.c tls_buf.c)
target_link_libraries(ibpt_protocol PUBLIC ibpt_base
  PRIVATE ibpt_kernel_types PkgConfig::CJSON PkgConfig::ZSTD OpenSSL::SSL OpenSSL::Crypto m)
