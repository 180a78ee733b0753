#!/bin/sh
# Make a private CA and the certificates of the aural-servo TLS router and its clients.
#
#   deploy/tls/make-certs.sh OUTDIR [ROUTER_NAME ...]
#
# ROUTER_NAME: every DNS name or IP address that clients use to reach the router (they go into
# the router certificate's subjectAltName; a client refuses a router whose certificate does not
# name the address it dialled). Default: localhost 127.0.0.1.
# Writes OUTDIR/ca.pem, ca.key and <role>.pem, <role>.key for router, service, base, speaker, observer;
# the common names are those the access-control list of router-tls-acl.json5 knows.
# Validity: DAYS (default 825) days. Keep ca.key offline once the certificates are made.
set -eu

[ $# -ge 1 ] || { echo "usage: $0 OUTDIR [ROUTER_NAME ...]" >&2; exit 2; }
out=$1
shift
[ $# -gt 0 ] || set -- localhost 127.0.0.1
days=${DAYS:-825}

san=""
for name in "$@"; do
    case $name in
        *:*) kind=IP ;;  # IPv6
        *[!0-9.]*) kind=DNS ;;
        *) kind=IP ;;  # dotted IPv4
    esac
    san="${san:+$san,}$kind:$name"
done

umask 077
mkdir -p "$out"
ext=$(mktemp)
trap 'rm -f "$ext" "$out"/*.csr' EXIT

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

key "$out/ca.key"
openssl req -x509 -new -key "$out/ca.key" -sha256 -days "$days" -subj "/CN=aural-servo CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$out/ca.pem"

# leaf ROLE COMMON_NAME EXTENDED_KEY_USAGE [SUBJECT_ALT_NAME]
leaf() {
    key "$out/$1.key"
    openssl req -new -key "$out/$1.key" -subj "/CN=$2" -out "$out/$1.csr"
    {
        echo "basicConstraints=critical,CA:FALSE"
        echo "keyUsage=critical,digitalSignature"
        echo "extendedKeyUsage=$3"
        [ -z "${4:-}" ] || echo "subjectAltName=$4"
    } > "$ext"
    openssl x509 -req -in "$out/$1.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -sha256 \
        -days "$days" -set_serial "0x$(openssl rand -hex 16)" -extfile "$ext" \
        -out "$out/$1.pem" 2>/dev/null
}

leaf router aural-servo-router serverAuth "$san"
leaf service aural-servo clientAuth
leaf base aural-servo-base clientAuth
leaf speaker aural-servo-speaker clientAuth
leaf observer aural-servo-observer clientAuth
chmod 0644 "$out"/*.pem
echo "made $out/{ca,router,service,base,observer}.{pem,key}; router names: $san"
