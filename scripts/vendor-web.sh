#!/usr/bin/env bash
# Fetches the dashboard's libraries named in web/vendor/packages.txt from the npm registry
# (`npm pack`), checks each tarball against its pinned sha512 integrity, and copies the
# named files into web/vendor/ (a package's LICENSE as LICENSE.<package>). The files are
# committed; the server embeds them, so neither building nor running needs the network.
set -euo pipefail
cd "$(dirname "$0")/.."
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
grep -v '^#' web/vendor/packages.txt | while read -r name version integrity files; do
    [ -n "$name" ] || continue
    tarball=$(cd "$work" && npm pack --silent "$name@$version")
    got="sha512-$(openssl dgst -sha512 -binary "$work/$tarball" | base64 -w0)"
    if [ "$got" != "$integrity" ]; then
        echo "vendor-web: $name@$version: integrity $got, pinned $integrity" >&2
        exit 1
    fi
    mkdir -p "$work/$name"
    tar -xzf "$work/$tarball" -C "$work/$name"
    for f in $files; do
        case "$f" in
            LICENSE*) cp "$work/$name/package/$f" "web/vendor/LICENSE.$name" ;;
            *) cp "$work/$name/package/$f" web/vendor/ ;;
        esac
    done
    echo "vendor-web: $name@$version"
done
