"""Print one summary line over several JUnit XML reports ('total: N passed, N failed')."""

import sys
import xml.etree.ElementTree as ET


def main(paths: list[str]) -> int:
    passed = failed = skipped = 0
    for path in paths:
        root = ET.parse(path).getroot()
        suites = [root] if root.tag == 'testsuite' else list(root.iter('testsuite'))
        for suite in suites:
            tests = int(suite.get('tests', 0))
            bad = int(suite.get('failures', 0)) + int(suite.get('errors', 0))
            skip = int(suite.get('skipped', 0))
            passed += tests - bad - skip
            failed += bad
            skipped += skip
    print(f'total: {passed} passed, {failed} failed, {skipped} skipped')
    if passed == 0:
        print('no test ran', file=sys.stderr)
        return 1
    return 1 if failed or skipped else 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
