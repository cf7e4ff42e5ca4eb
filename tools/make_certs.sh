#!/usr/bin/env bash
# Create a private CA and one TLS certificate per bus identity, for deploy/zenoh/secure-*.json5.
#
#   tools/make_certs.sh [OUT_DIR] [ROUTER_HOST ...]
#
# OUT_DIR defaults to var/certs (git-ignored: private keys never enter the repository).
# Each identity gets OUT_DIR/<name>.pem (certificate) and OUT_DIR/<name>.key (private key);
# the certificate's common name IS the identity that deploy/zenoh/secure-router.json5 grants
# rights to, so a service can only act as the name its certificate was issued for.
# The router certificate's subjectAltName lists localhost, 127.0.0.1 and every ROUTER_HOST
# given (the names or addresses clients dial). Existing files are kept, so re-running adds
# missing identities without invalidating the ones already handed out; delete OUT_DIR to
# start over with a new CA.
set -euo pipefail

OUT=${1:-var/certs}
shift || true
IDENTITIES=(sim perception reasoning part_learning pose_solver supervisor operator evaluator)
DAYS=${HANGING_CERT_DAYS:-825}

mkdir -p "$OUT"
chmod 700 "$OUT"
umask 077

new_key() {  # EC P-256 keys in PKCS#8, which rustls (Zenoh's TLS) reads directly
  [ -f "$1" ] || openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1"
}

if [ ! -f "$OUT/ca.pem" ]; then
  new_key "$OUT/ca.key"
  openssl req -x509 -new -key "$OUT/ca.key" -sha256 -days "$DAYS" -subj "/CN=hanging-around CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$OUT/ca.pem" 2>/dev/null
fi

issue() {  # issue NAME EXTENSIONS: a leaf certificate with CN=NAME signed by the CA
  local name=$1 ext=$2
  [ -f "$OUT/$name.pem" ] && return 0
  new_key "$OUT/$name.key"
  openssl req -new -key "$OUT/$name.key" -subj "/CN=$name" -out "$OUT/$name.csr" 2>/dev/null
  printf '%b' "$ext" > "$OUT/$name.ext"
  openssl x509 -req -in "$OUT/$name.csr" -CA "$OUT/ca.pem" -CAkey "$OUT/ca.key" \
    -CAcreateserial -sha256 -days "$DAYS" -extfile "$OUT/$name.ext" -out "$OUT/$name.pem" 2>/dev/null
  rm -f "$OUT/$name.csr" "$OUT/$name.ext"
}

san="DNS:localhost,IP:127.0.0.1"
for host in "$@"; do
  if [[ $host =~ ^[0-9.]+$ || $host == *:* ]]; then san+=",IP:$host"; else san+=",DNS:$host"; fi
done
issue router "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=$san\n"
for name in "${IDENTITIES[@]}"; do
  issue "$name" "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=clientAuth\nsubjectAltName=DNS:$name\n"
done
chmod 600 "$OUT"/*.key
chmod 644 "$OUT"/*.pem
echo "certificates in $OUT: ca.pem router.pem ${IDENTITIES[*]/%/.pem}"
