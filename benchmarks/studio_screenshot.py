"""Screenshot of HOGAN Studio in headless Chromium (for the README): ``assets/studio.png``.

    python benchmarks/studio_screenshot.py [--out assets/studio.png] [--chromium /usr/bin/chromium]

Serves the studio on a free local port in this process, opens it with Playwright driving the
system Chromium (``executable_path``; no browser download), moves a few sliders through the page
(index and middle curl, wrist, camera azimuth), writes a text into the object's texture where the
camera sees it, turns the keypoint and mask panels on, waits for the generated image and saves
the page.
"""
import argparse
import os
import socket
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def set_slider(page, elem_id: str, value: float) -> None:
    """Type ``value`` into a slider's number box and press Enter, as a user would."""
    box = page.locator(f"#{elem_id} input[type=number]")
    box.fill(str(value))
    box.press("Enter")


def wait_for_new_image(page, old_src: str, timeout_ms: int = 60_000) -> str:
    page.wait_for_function("s => document.querySelector('#studio-output img').src !== s", arg=old_src,
                           timeout=timeout_ms)
    return page.locator("#studio-output img").get_attribute("src")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=os.path.join(ROOT, "assets", "studio.png"))
    p.add_argument("--chromium", default=os.environ.get("HOGAN_CHROMIUM", "/usr/bin/chromium"))
    p.add_argument("--width", type=int, default=1400)
    args = p.parse_args(argv)
    if not os.path.isfile(args.chromium):
        print(f"error: no Chromium at {args.chromium} (apt-get install chromium, or --chromium PATH)", file=sys.stderr)
        return 2
    import torch
    from playwright.sync_api import sync_playwright

    from hogan.apps.common import load_inference
    from hogan.apps.studio import Studio, build_app, default_threads, launch

    torch.set_num_threads(default_threads())  # as the command line does
    studio = Studio(load_inference, num_samples=8)  # loaded on the studio's compute thread, as the CLI does
    app = build_app(studio)
    url = launch(app, port=_free_port(), block=False, quiet=True)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=args.chromium, headless=True)
            page = browser.new_page(viewport={"width": args.width, "height": 1000})
            page.goto(url, wait_until="load")
            page.wait_for_selector("#studio-output img", timeout=90_000)
            src = page.locator("#studio-output img").get_attribute("src")
            for elem, value in (("studio-curl-1", 0.6), ("studio-curl-2", 0.4), ("studio-wrist-2", 12),
                                ("studio-orbit-0", 18)):
                set_slider(page, elem, value)
                src = wait_for_new_image(page, src)
            page.locator("#studio-texture-mode").get_by_text("text").click()
            src = wait_for_new_image(page, src)
            page.locator("#studio-texture-place").click()  # the text where the camera sees the object
            src = wait_for_new_image(page, src)
            set_slider(page, "studio-texture-scale", 0.7)
            src = wait_for_new_image(page, src)
            page.locator("#studio-keypoints input").check()
            src = wait_for_new_image(page, src)
            page.locator("#studio-masks input").check()
            src = wait_for_new_image(page, src)
            page.wait_for_timeout(1500)  # let the browser settle, then one more update for the timing line
            set_slider(page, "studio-orbit-1", 6)
            wait_for_new_image(page, src)
            page.wait_for_timeout(500)
            os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
            page.screenshot(path=args.out, full_page=True)
            timing = page.locator("#studio-timing").inner_text()
            browser.close()
    finally:
        app.close()
        studio.close()
    print(f"[hogan] wrote {args.out} ({timing})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
