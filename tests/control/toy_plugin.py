"""pytest plugin (``-p toy_plugin``): registers the toy controller before the tests are collected."""

import toy_controller

toy_controller.register()
