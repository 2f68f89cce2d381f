#!/usr/bin/env bash
# Real V4L2 devices for bevloc's v4l2 source without camera hardware or kernel modules on
# the host: boots Debian's own kernel under qemu-system (software emulation, -accel tcg) with
# an initramfs holding busybox, the `vivid` test driver and its dependencies (from the same
# kernel package), and the static bevloc-v4l2-check. `vivid n_devs=6` gives six capture
# devices; the check captures synchronized frame sets through V4l2Source and preprocesses
# every frame. The guest prints the check's output on the serial console; this script exits
# with the check's exit code.
#
#   board/vivid/run.sh [x86_64|aarch64]
#
# Needs (Debian): qemu-system-x86 or qemu-system-arm, busybox-static, cpio, kmod, and for
# aarch64 gcc-aarch64-linux-gnu, libc6-dev-arm64-cross and `dpkg --add-architecture arm64`
# (the arm64 kernel and busybox packages). Work files go to target/vivid/<arch>/.
set -euo pipefail
arch="${1:-x86_64}"
cd "$(dirname "$0")/../.."
root="$PWD"
work="$root/target/vivid/$arch"
mkdir -p "$work"

# The capture: six 640x360 YUYV devices (a vivid webcam size with the rig's 16:9 aspect) at
# 10 fps. vivid's devices free-run, each from its own STREAMON, so their phases are arbitrary
# (a car's cameras are triggered together); the set tolerance is therefore one frame period.
devices=6 width=640 height=360 fps=10 sets="${SETS:-5}"
tolerance_ms=100

case "$arch" in
x86_64)
    deb_arch=amd64 target=x86_64-unknown-linux-gnu console=ttyS0
    qemu=(qemu-system-x86_64 -accel tcg -m 1024 -smp 2)
    busybox_deb=""
    ;;
aarch64)
    deb_arch=arm64 target=aarch64-unknown-linux-gnu console=ttyAMA0
    qemu=(qemu-system-aarch64 -M virt -cpu max -m 1024 -smp 2)
    busybox_deb="busybox-static:arm64"
    ;;
*)
    echo "usage: $0 [x86_64|aarch64]" >&2
    exit 2
    ;;
esac

echo "-- kernel: Debian's linux-image-$deb_arch"
kpkg="$(apt-cache depends "linux-image-$deb_arch" | awk '/Depends: linux-image-/ {print $2; exit}')"
kpkg="${kpkg%%:*}"
kver="${kpkg#linux-image-}"
if [ ! -d "$work/kroot/lib/modules/$kver" ]; then
    (cd "$work" && rm -f linux-image-*.deb && apt-get download "$kpkg:$deb_arch" >/dev/null 2>&1)
    rm -rf "$work/kroot" && dpkg-deb -x "$work"/linux-image-*.deb "$work/kroot"
    depmod -b "$work/kroot" "$kver"
fi

echo "-- bevloc-v4l2-check for $target, static"
CARGO_TARGET_DIR="$root/target/static" RUSTFLAGS="-C target-feature=+crt-static" \
    cargo build --quiet --release --target "$target" -p bevloc-v4l2-check
check="$root/target/static/$target/release/bevloc-v4l2-check"

echo "-- initramfs"
ird="$work/initramfs"
rm -rf "$ird" && mkdir -p "$ird"/{bin,dev,proc,sys,modules}
if [ -n "$busybox_deb" ]; then
    if [ ! -f "$work/busybox/bin/busybox" ]; then
        (cd "$work" && rm -f busybox-static_*.deb && apt-get download "$busybox_deb" >/dev/null 2>&1)
        dpkg-deb -x "$work"/busybox-static_*.deb "$work/busybox"
    fi
    cp "$work/busybox/bin/busybox" "$ird/bin/busybox"
else
    cp "$(command -v busybox)" "$ird/bin/busybox"
fi
cp "$check" "$ird/bevloc-v4l2-check"
# vivid and what it needs, in load order.
modprobe -d "$work/kroot" -S "$kver" --show-depends vivid | awk '$1 == "insmod" {print $2}' > "$work/modules.txt"
: > "$ird/modules/order"
while read -r ko; do
    cp "$ko" "$ird/modules/"
    basename "$ko" >> "$ird/modules/order"
done < "$work/modules.txt"
list=$(seq -s, 0 $((devices - 1)) | sed 's#\([0-9]\+\)#/dev/video\1#g')
ones=$(printf '0x1,%.0s' $(seq "$devices")); ones="${ones%,}"
cat > "$ird/init" <<INIT
#!/bin/busybox sh
/bin/busybox --install -s /bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
for m in \$(cat /modules/order); do
    case "\$m" in
    vivid.ko) insmod /modules/\$m n_devs=$devices node_types=$ones ;;
    *) insmod /modules/\$m ;;
    esac || echo "insmod \$m failed"
done
ls /dev/video* 2>&1
echo "v4l2-check-start"
RUST_LOG=info RUST_LOG_STYLE=never /bevloc-v4l2-check --devices $list --width $width --height $height --format yuyv \
    --fps $fps --sets $sets --max-sets 60 --tolerance-ms $tolerance_ms --timeout-ms 3000
echo "v4l2-check-exit=\$?"
echo "v4l2-unplug-start"
# A camera that disappears mid-run: camera 2 unplugged (vivid's Disconnect control) after the
# first complete set; the source must report it missing, reopen it and give complete sets again.
RUST_LOG=info RUST_LOG_STYLE=never /bevloc-v4l2-check --devices $list --width $width --height $height --format yuyv \
    --fps $fps --sets 3 --max-sets 80 --tolerance-ms $tolerance_ms --timeout-ms 500 --disconnect 2
echo "v4l2-unplug-exit=\$?"
poweroff -f
INIT
chmod +x "$ird/init"
(cd "$ird" && find . | cpio -o -H newc --quiet | gzip -1) > "$work/initramfs.cpio.gz"

echo "-- boot ($kver, ${qemu[0]}, TCG)"
start=$(date +%s)
timeout 600 "${qemu[@]}" -kernel "$work/kroot/boot/vmlinuz-$kver" -initrd "$work/initramfs.cpio.gz" \
    -append "console=$console panic=-1 loglevel=3" -nographic -no-reboot -monitor none \
    | tr -d '\r' | tee "$work/console.log" | sed -n '/v4l2-check-start/,/v4l2-unplug-exit/p'
echo "-- $(($(date +%s) - start)) s from boot to power-off"
rc=$(sed -n 's/^v4l2-check-exit=\([0-9]*\)$/\1/p' "$work/console.log")
unplug=$(sed -n 's/^v4l2-unplug-exit=\([0-9]*\)$/\1/p' "$work/console.log")
if [ -z "$rc" ] || [ -z "$unplug" ]; then
    echo "the checks did not run; console: $work/console.log"
    tail -20 "$work/console.log"
    exit 1
fi
echo "-- capture check exit $rc, unplug check exit $unplug"
[ "$rc" = 0 ] && [ "$unplug" = 0 ]
