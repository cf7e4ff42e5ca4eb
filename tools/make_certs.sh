#!/usr/bin/env bash
# Create a private CA and one TLS certificate per bus identity, for deploy/zenoh/secure-*.json5.
#
#   tools/make_certs.sh [OUT_DIR] [ROUTER_HOST ...]
#
# Needs only openssl. OUT_DIR defaults to var/certs (git-ignored: private keys never enter
# the repository). Each identity gets OUT_DIR/<name>.pem (certificate) and OUT_DIR/<name>.key
# (private key, mode 600); the certificate's common name IS the identity the router's access
# control grants rights to. The router certificate's subjectAltName lists localhost,
# 127.0.0.1 and every ROUTER_HOST given (the names or addresses clients dial).
# Existing files are kept, so re-running adds missing identities without invalidating those
# already handed out; delete OUT_DIR to start over with a new CA.
# HANGING_CERT_IDENTITIES replaces the identity list; HANGING_CERT_DAYS the validity.
set -euo pipefail

OUT=${1:-var/certs}
shift || true
DEFAULT_IDENTITIES="sim perception reasoning part_learning pose_solver supervisor operator"
read -r -a IDENTITIES <<< "${HANGING_CERT_IDENTITIES:-$DEFAULT_IDENTITIES}"
DAYS=${HANGING_CERT_DAYS:-825}

mkdir -p "$OUT"
chmod 700 "$OUT"
umask 077

new_key() {  # EC P-256 in PKCS#8, which rustls (Zenoh's TLS) reads directly
  [ -f "$1" ] || openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1"
}

if [ ! -f "$OUT/ca.pem" ]; then
  new_key "$OUT/ca.key"
  openssl req -x509 -new -key "$OUT/ca.key" -sha256 -days "$DAYS" \
    -subj "/CN=hanging-around CA" -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" -out "$OUT/ca.pem" 2>/dev/null
fi

issue() {  # issue NAME USAGE SAN: a leaf certificate with CN=NAME signed by the CA
  local name=$1 usage=$2 san=$3
  [ -f "$OUT/$name.pem" ] && return 0
  new_key "$OUT/$name.key"
  openssl req -new -key "$OUT/$name.key" -subj "/CN=$name" -out "$OUT/$name.csr" 2>/dev/null
  printf 'basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n' > "$OUT/$name.ext"
  printf 'extendedKeyUsage=%s\nsubjectAltName=%s\n' "$usage" "$san" >> "$OUT/$name.ext"
  openssl x509 -req -in "$OUT/$name.csr" -CA "$OUT/ca.pem" -CAkey "$OUT/ca.key" \
    -CAcreateserial -sha256 -days "$DAYS" -extfile "$OUT/$name.ext" \
    -out "$OUT/$name.pem" 2>/dev/null
  rm -f "$OUT/$name.csr" "$OUT/$name.ext"
}

san="DNS:localhost,IP:127.0.0.1"
for host in "$@"; do
  if [[ $host =~ ^[0-9.]+$ || $host == *:* ]]; then san+=",IP:$host"; else san+=",DNS:$host"; fi
done
# The router serves clients and, towards other hosts' routers, is a client itself.
issue router "serverAuth,clientAuth" "$san"
for name in "${IDENTITIES[@]}"; do
  issue "$name" "clientAuth" "DNS:$name"
done
chmod 600 "$OUT"/*.key
chmod 644 "$OUT"/*.pem
echo "certificates in $OUT: ca.pem router.pem ${IDENTITIES[*]/%/.pem}"
