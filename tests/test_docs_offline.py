"""/docs and /redoc render on a PC without internet: their assets come from the server."""

import pytest
from serverutil import running_server


@pytest.mark.parametrize(
    ("path", "drawn"),
    [("/docs", ".swagger-ui .opblock-summary-path"), ("/redoc", "[data-section-id] h2, .menu-content label")],
)
def test_docs_render_with_the_network_cut_off(browser, tmp_path, path, drawn):
    with running_server(tmp_path) as (base, _):  # the API alone
        page = browser.new_page()
        outside = []

        def only_loopback(route):
            if route.request.url.startswith(base):
                route.continue_()
            else:  # the internet is not there
                outside.append((route.request.resource_type, route.request.url))
                route.abort()

        page.route("**/*", only_loopback)
        page.goto(base + path)
        page.locator(drawn).first.wait_for(timeout=30_000)
        assert "/api/state" in page.content()
        # ReDoc's footer asks for its maker's logo (an image, left out); nothing it needs to work
        needed = [(kind, url) for kind, url in outside if kind in ("script", "stylesheet", "fetch", "xhr", "font")]
        assert needed == [], f"{path} needs {needed}"
        page.close()
