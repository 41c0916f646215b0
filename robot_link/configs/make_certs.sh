#!/bin/sh
# A lab CA and one certificate per robot and per operator, for zenoh TLS with
# mutual authentication (SECURITY.md). Usage, in the folder the configs name:
#   sh make_certs.sh robot pilot viewer            # CNs; add robot hostnames/IPs below
# Keys are EC P-256; every certificate serves both sides (serverAuth, clientAuth).
set -eu
SAN="${LEGNAV_CERT_SAN:-DNS:localhost,IP:127.0.0.1}"   # e.g. DNS:laikago.lab,IP:192.168.1.20
DAYS="${LEGNAV_CERT_DAYS:-365}"
if [ ! -f ca.pem ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days "$DAYS" \
    -keyout ca-key.pem -out ca.pem -subj "/CN=legnav lab CA" 2>/dev/null
  chmod 600 ca-key.pem
fi
for who in "$@"; do
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$who-key.pem" -out "$who.csr" -subj "/CN=$who" 2>/dev/null
  printf 'subjectAltName=%s\nextendedKeyUsage=serverAuth,clientAuth\nbasicConstraints=CA:FALSE\n' "$SAN" > "$who.ext"
  openssl x509 -req -in "$who.csr" -CA ca.pem -CAkey ca-key.pem -CAcreateserial -days "$DAYS" \
    -out "$who.pem" -extfile "$who.ext" 2>/dev/null
  rm -f "$who.csr" "$who.ext"
  chmod 600 "$who-key.pem"
  echo "made $who.pem / $who-key.pem (CN=$who, $SAN)"
done
