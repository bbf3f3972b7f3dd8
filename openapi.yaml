openapi: 3.1.0
info:
  title: scar3d
  description: 'Keeps 3D Gaussian Splatting models of real places up to date: upload
    a site''s

    baseline, then sparse batches of new photos; each batch job registers them, finds
    added and removed

    objects and commits the next scene version. Errors are RFC 9457 problem+json.'
  version: 0.1.0
paths:
  /v1/sites:
    get:
      tags:
      - sites
      summary: List Sites
      description: Every site (admin) or the key's own site.
      operationId: list_sites_v1_sites_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                items:
                  $ref: '#/components/schemas/SitePublic'
                type: array
                title: Response List Sites V1 Sites Get
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
    post:
      tags:
      - sites
      summary: Create Site
      description: Create a site (admin key).
      operationId: create_site_v1_sites_post
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/SiteCreate'
        required: true
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/SitePublic'
          links:
            get_site_v1_sites__site__get:
              operationId: get_site_v1_sites__site__get
              parameters:
                site: $response.body#/name
            list_versions_v1_sites__site__versions_get:
              operationId: list_versions_v1_sites__site__versions_get
              parameters:
                site: $response.body#/name
            list_jobs_v1_sites__site__jobs_get:
              operationId: list_jobs_v1_sites__site__jobs_get
              parameters:
                site: $response.body#/name
            upload_baseline_v1_sites__site__baseline_post:
              operationId: upload_baseline_v1_sites__site__baseline_post
              parameters:
                site: $response.body#/name
            upload_batch_v1_sites__site__batches_post:
              operationId: upload_batch_v1_sites__site__batches_post
              parameters:
                site: $response.body#/name
            refit_v1_sites__site__refit_post:
              operationId: refit_v1_sites__site__refit_post
              parameters:
                site: $response.body#/name
            list_changes_v1_sites__site__changes_get:
              operationId: list_changes_v1_sites__site__changes_get
              parameters:
                site: $response.body#/name
            set_retention_v1_sites__site__retention_put:
              operationId: set_retention_v1_sites__site__retention_put
              parameters:
                site: $response.body#/name
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/sites/{site}:
    get:
      tags:
      - sites
      summary: Get Site
      operationId: get_site_v1_sites__site__get
      parameters:
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/SitePublic'
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/sites/{site}/retention:
    put:
      tags:
      - sites
      summary: Set Retention
      description: Give the site its own retention policy (admin key); `scar3d gc`
        and the service apply it.
      operationId: set_retention_v1_sites__site__retention_put
      parameters:
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/Retention'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/SitePublic'
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
    delete:
      tags:
      - sites
      summary: Reset Retention
      description: The site follows the server's retention policy (SCAR3D_RETENTION)
        again.
      operationId: reset_retention_v1_sites__site__retention_delete
      parameters:
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/SitePublic'
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/sites/{site}/changes:
    get:
      tags:
      - sites
      summary: List Changes
      description: Change objects found by the site's batch jobs, oldest first, with
        the version each committed.
      operationId: list_changes_v1_sites__site__changes_get
      parameters:
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      - name: since
        in: query
        required: false
        schema:
          type: integer
          maximum: 2147483647
          minimum: 0
          description: Only changes of versions after this one.
          default: 0
          title: Since
        description: Only changes of versions after this one.
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                type: array
                items:
                  $ref: '#/components/schemas/ChangePublic'
                title: Response List Changes V1 Sites  Site  Changes Get
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/sites/{site}/versions:
    get:
      tags:
      - versions
      summary: List Versions
      operationId: list_versions_v1_sites__site__versions_get
      parameters:
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                type: array
                items:
                  $ref: '#/components/schemas/VersionPublic'
                title: Response List Versions V1 Sites  Site  Versions Get
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/sites/{site}/versions/{ref}:
    get:
      tags:
      - versions
      summary: Get Version
      description: A version's metadata; `latest` follows the newest. ETag = the version
        number.
      operationId: get_version_v1_sites__site__versions__ref__get
      parameters:
      - name: ref
        in: path
        required: true
        schema:
          type: string
          title: Ref
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      - name: If-None-Match
        in: header
        required: false
        schema:
          anyOf:
          - type: string
          - type: 'null'
          title: If-None-Match
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/VersionPublic'
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '304':
          description: Not modified
  /v1/sites/{site}/versions/{ref}/scene.ply:
    get:
      tags:
      - versions
      summary: Scene Ply
      operationId: scene_ply_v1_sites__site__versions__ref__scene_ply_get
      parameters:
      - name: ref
        in: path
        required: true
        schema:
          type: string
          title: Ref
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      responses:
        '200':
          description: Successful Response
          content:
            application/octet-stream: {}
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/sites/{site}/versions/{ref}/cameras.json:
    get:
      tags:
      - versions
      summary: Cameras Json
      operationId: cameras_json_v1_sites__site__versions__ref__cameras_json_get
      parameters:
      - name: ref
        in: path
        required: true
        schema:
          type: string
          title: Ref
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      responses:
        '200':
          description: Successful Response
          content:
            application/json: {}
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/sites/{site}/versions/{ref}/bundle.zip:
    get:
      tags:
      - versions
      summary: Bundle Zip
      description: The complete bundle (manifest, scene, cameras, sfm/, images/) as
        one zip.
      operationId: bundle_zip_v1_sites__site__versions__ref__bundle_zip_get
      parameters:
      - name: ref
        in: path
        required: true
        schema:
          type: string
          title: Ref
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      responses:
        '200':
          description: Successful Response
          content:
            application/zip: {}
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/sites/{site}/versions/{ref}/render:
    get:
      tags:
      - versions
      summary: Render
      description: A PNG of the version's scene seen from one of its cameras.
      operationId: render_v1_sites__site__versions__ref__render_get
      parameters:
      - name: ref
        in: path
        required: true
        schema:
          type: string
          title: Ref
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      - name: camera
        in: query
        required: true
        schema:
          type: string
          description: Name of a camera in the version's cameras.json.
          title: Camera
        description: Name of a camera in the version's cameras.json.
      - name: width
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 8192
            minimum: 16
          - type: 'null'
          description: Output width (aspect kept).
          title: Width
        description: Output width (aspect kept).
      responses:
        '200':
          description: Successful Response
          content:
            image/png: {}
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/sites/{site}/versions/{ref}/pin:
    put:
      tags:
      - versions
      summary: Pin Version
      description: Keep the version whatever the retention policy says, until it is
        unpinned.
      operationId: pin_version_v1_sites__site__versions__ref__pin_put
      parameters:
      - name: ref
        in: path
        required: true
        schema:
          type: string
          title: Ref
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/VersionPublic'
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
    delete:
      tags:
      - versions
      summary: Unpin Version
      description: Let the retention policy decide about the version again.
      operationId: unpin_version_v1_sites__site__versions__ref__pin_delete
      parameters:
      - name: ref
        in: path
        required: true
        schema:
          type: string
          title: Ref
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/VersionPublic'
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/sites/{site}/baseline:
    post:
      tags:
      - batches
      summary: Upload Baseline
      description: 'Dense photos → a build job (SfM + training); PLY + COLMAP model
        + photos, or one bundle.zip →

        an import job. Each makes version 1 of the site.'
      operationId: upload_baseline_v1_sites__site__baseline_post
      parameters:
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      - name: Idempotency-Key
        in: header
        required: false
        schema:
          anyOf:
          - type: string
          - type: 'null'
          description: 'Same key + same content: the same job; new content: 422.'
          title: Idempotency-Key
        description: 'Same key + same content: the same job; new content: 422.'
      requestBody:
        content:
          multipart/form-data:
            schema:
              $ref: '#/components/schemas/Body_upload_baseline_v1_sites__site__baseline_post'
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobPublic'
          links:
            get_job_v1_jobs__job_id__get:
              operationId: get_job_v1_jobs__job_id__get
              parameters:
                job_id: $response.body#/id
            cancel_job_v1_jobs__job_id__cancel_post:
              operationId: cancel_job_v1_jobs__job_id__cancel_post
              parameters:
                job_id: $response.body#/id
            retry_job_v1_jobs__job_id__retry_post:
              operationId: retry_job_v1_jobs__job_id__retry_post
              parameters:
                job_id: $response.body#/id
            job_result_v1_jobs__job_id__result_get:
              operationId: job_result_v1_jobs__job_id__result_get
              parameters:
                job_id: $response.body#/id
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/sites/{site}/batches:
    post:
      tags:
      - batches
      summary: Upload Batch
      description: 'Sparse post-change photos → a batch job: register, detect, update,
        commit the next version.'
      operationId: upload_batch_v1_sites__site__batches_post
      parameters:
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      - name: Idempotency-Key
        in: header
        required: false
        schema:
          anyOf:
          - type: string
          - type: 'null'
          description: 'Same key + same content: the same job; new content: 422.'
          title: Idempotency-Key
        description: 'Same key + same content: the same job; new content: 422.'
      requestBody:
        required: true
        content:
          multipart/form-data:
            schema:
              $ref: '#/components/schemas/Body_upload_batch_v1_sites__site__batches_post'
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobPublic'
          links:
            get_job_v1_jobs__job_id__get:
              operationId: get_job_v1_jobs__job_id__get
              parameters:
                job_id: $response.body#/id
            cancel_job_v1_jobs__job_id__cancel_post:
              operationId: cancel_job_v1_jobs__job_id__cancel_post
              parameters:
                job_id: $response.body#/id
            retry_job_v1_jobs__job_id__retry_post:
              operationId: retry_job_v1_jobs__job_id__retry_post
              parameters:
                job_id: $response.body#/id
            job_result_v1_jobs__job_id__result_get:
              operationId: job_result_v1_jobs__job_id__result_get
              parameters:
                job_id: $response.body#/id
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/sites/{site}/refit:
    post:
      tags:
      - batches
      summary: Refit
      description: 'A job that re-fits the whole 3DGS from all the site''s current
        photos (the baseline''s and every

        batch''s, each without the regions later changes made stale) and commits it
        as the next version.

        For a chain of local updates that has drifted; it runs after the site''s queued
        jobs.'
      operationId: refit_v1_sites__site__refit_post
      parameters:
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      requestBody:
        content:
          application/json:
            schema:
              anyOf:
              - $ref: '#/components/schemas/RefitRequest'
              - type: 'null'
              title: Request
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobPublic'
          links:
            get_job_v1_jobs__job_id__get:
              operationId: get_job_v1_jobs__job_id__get
              parameters:
                job_id: $response.body#/id
            cancel_job_v1_jobs__job_id__cancel_post:
              operationId: cancel_job_v1_jobs__job_id__cancel_post
              parameters:
                job_id: $response.body#/id
            retry_job_v1_jobs__job_id__retry_post:
              operationId: retry_job_v1_jobs__job_id__retry_post
              parameters:
                job_id: $response.body#/id
            job_result_v1_jobs__job_id__result_get:
              operationId: job_result_v1_jobs__job_id__result_get
              parameters:
                job_id: $response.body#/id
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/jobs/{job_id}:
    get:
      tags:
      - jobs
      summary: Get Job
      description: State, stage and progress; `Retry-After` while the job has not
        finished.
      operationId: get_job_v1_jobs__job_id__get
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobPublic'
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/jobs/{job_id}/cancel:
    post:
      tags:
      - jobs
      summary: Cancel Job
      description: Cancel a queued job now; a running one stops at its next progress
        report.
      operationId: cancel_job_v1_jobs__job_id__cancel_post
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobPublic'
          links:
            get_job_v1_jobs__job_id__get:
              operationId: get_job_v1_jobs__job_id__get
              parameters:
                job_id: $response.body#/id
            retry_job_v1_jobs__job_id__retry_post:
              operationId: retry_job_v1_jobs__job_id__retry_post
              parameters:
                job_id: $response.body#/id
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/jobs/{job_id}/retry:
    post:
      tags:
      - jobs
      summary: Retry Job
      description: Run a failed or cancelled job's upload again as a new job (its
        `Location`); the old job stays.
      operationId: retry_job_v1_jobs__job_id__retry_post
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobPublic'
          links:
            get_job_v1_jobs__job_id__get:
              operationId: get_job_v1_jobs__job_id__get
              parameters:
                job_id: $response.body#/id
            cancel_job_v1_jobs__job_id__cancel_post:
              operationId: cancel_job_v1_jobs__job_id__cancel_post
              parameters:
                job_id: $response.body#/id
            retry_job_v1_jobs__job_id__retry_post:
              operationId: retry_job_v1_jobs__job_id__retry_post
              parameters:
                job_id: $response.body#/id
            job_result_v1_jobs__job_id__result_get:
              operationId: job_result_v1_jobs__job_id__result_get
              parameters:
                job_id: $response.body#/id
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/sites/{site}/jobs:
    get:
      tags:
      - jobs
      summary: List Jobs
      description: The site's jobs, newest first.
      operationId: list_jobs_v1_sites__site__jobs_get
      parameters:
      - name: site
        in: path
        required: true
        schema:
          type: string
          title: Site
      - name: state
        in: query
        required: false
        schema:
          anyOf:
          - enum:
            - queued
            - running
            - succeeded
            - failed
            - cancelled
            type: string
          - type: 'null'
          title: State
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 500
          minimum: 1
          default: 100
          title: Limit
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                type: array
                items:
                  $ref: '#/components/schemas/JobPublic'
                title: Response List Jobs V1 Sites  Site  Jobs Get
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/jobs/{job_id}/result:
    get:
      tags:
      - jobs
      summary: Job Result
      description: 'Per view: registration status, pose, mask URLs, labelled regions;
        change objects; the masks at the

        batch''s extra target cameras; the new version.'
      operationId: job_result_v1_jobs__job_id__result_get
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                type: object
                additionalProperties: true
                title: Response Job Result V1 Jobs  Job Id  Result Get
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/jobs/{job_id}/recording.rrd:
    get:
      tags:
      - jobs
      summary: Recording
      description: 'The job''s rerun recording; with the signed `token` of the job''s
        links no key is needed (the

        rerun web viewer opens it by URL), and CORS allows any origin.'
      operationId: recording_v1_jobs__job_id__recording_rrd_get
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      - name: token
        in: query
        required: false
        schema:
          anyOf:
          - type: string
          - type: 'null'
          description: Signed link token from the job's links.
          title: Token
        description: Signed link token from the job's links.
      responses:
        '200':
          description: Successful Response
          content:
            application/octet-stream: {}
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/jobs/{job_id}/views/{name}/{kind}.png:
    get:
      tags:
      - jobs
      summary: View Image
      description: 'A view''s change, addition or removal mask (PNG 0/255), the photo
        it was computed on, or the

        baseline render it was compared with.'
      operationId: view_image_v1_jobs__job_id__views__name___kind__png_get
      parameters:
      - name: name
        in: path
        required: true
        schema:
          type: string
          title: Name
      - name: kind
        in: path
        required: true
        schema:
          enum:
          - change
          - addition
          - removal
          - photo
          - render
          type: string
          title: Kind
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '200':
          description: Successful Response
          content:
            image/png: {}
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/jobs/{job_id}/targets/{name}/{kind}.png:
    get:
      tags:
      - jobs
      summary: Target Image
      description: 'The change, addition or removal mask (PNG 0/255) at one of the
        batch''s extra target cameras, or

        the baseline rendered there.'
      operationId: target_image_v1_jobs__job_id__targets__name___kind__png_get
      parameters:
      - name: name
        in: path
        required: true
        schema:
          type: string
          title: Name
      - name: kind
        in: path
        required: true
        schema:
          enum:
          - change
          - addition
          - removal
          - render
          type: string
          title: Kind
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '200':
          description: Successful Response
          content:
            image/png: {}
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/keys:
    get:
      tags:
      - keys
      summary: List Keys
      operationId: list_keys_v1_keys_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                items:
                  $ref: '#/components/schemas/KeyPublic'
                type: array
                title: Response List Keys V1 Keys Get
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
    post:
      tags:
      - keys
      summary: Create Key
      description: A key for one site, 'read' or 'write' scope; the secret is in this
        answer only.
      operationId: create_key_v1_keys_post
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/KeyCreate'
        required: true
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/KeyCreated'
          links:
            revoke_key_v1_keys__key_id__delete:
              operationId: revoke_key_v1_keys__key_id__delete
              parameters:
                key_id: $response.body#/id
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/keys/{key_id}:
    delete:
      tags:
      - keys
      summary: Revoke Key
      operationId: revoke_key_v1_keys__key_id__delete
      parameters:
      - name: key_id
        in: path
        required: true
        schema:
          type: integer
          title: Key Id
      responses:
        '204':
          description: Successful Response
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/healthz:
    get:
      tags:
      - health
      summary: Healthz
      description: The process answers.
      operationId: healthz_v1_healthz_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v1/readyz:
    get:
      tags:
      - health
      summary: Readyz
      description: The database and the artifact store can be reached.
      operationId: readyz_v1_readyz_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Service Unavailable
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
  /v1/metrics:
    get:
      tags:
      - health
      summary: Metrics
      description: Prometheus text format.
      operationId: metrics_v1_metrics_get
      responses:
        '200':
          description: Successful Response
          content:
            text/plain: {}
        '400':
          description: Bad request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No or invalid API key
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The key may not do this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Conflicts with the current state
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '410':
          description: Deleted by the retention rules
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '415':
          description: Unsupported media type
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Invalid request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '500':
          description: Internal error
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
components:
  schemas:
    Body_upload_baseline_v1_sites__site__baseline_post:
      properties:
        images:
          anyOf:
          - items:
              type: string
              format: binary
              contentMediaType: application/octet-stream
            type: array
          - type: 'null'
          title: Images
          description: 'The photos (JPEG, PNG or WebP): dense photos to build from,
            or an import''s.'
        ply:
          anyOf:
          - type: string
            format: binary
            contentMediaType: application/octet-stream
          - type: 'null'
          title: Ply
          description: 'A trained 3DGS (reference PLY layout): import it.'
        colmap:
          anyOf:
          - items:
              type: string
              format: binary
              contentMediaType: application/octet-stream
            type: array
          - type: 'null'
          title: Colmap
          description: 'With ''ply'': the COLMAP model (cameras/images/points3D .bin
            or .txt).'
        bundle:
          anyOf:
          - type: string
            format: binary
            contentMediaType: application/octet-stream
          - type: 'null'
          title: Bundle
          description: 'A version''s bundle.zip as GET .../versions/{ref}/bundle.zip
            gives it: import it (instead of images, ply and colmap; moving a site
            between servers, restoring a backup).'
        webhook_url:
          anyOf:
          - type: string
          - type: 'null'
          title: Webhook Url
          description: URL called (POST, JSON) once when the job ends; retried with
            back-off.
      type: object
      title: Body_upload_baseline_v1_sites__site__baseline_post
    Body_upload_batch_v1_sites__site__batches_post:
      properties:
        images:
          items:
            type: string
            format: binary
            contentMediaType: application/octet-stream
          type: array
          title: Images
          description: The photos (JPEG, PNG or WebP).
        intrinsics:
          anyOf:
          - type: string
            format: binary
            contentMediaType: application/octet-stream
          - type: 'null'
          title: Intrinsics
          description: cameras.json with the photos' intrinsics, by file name.
        priors:
          anyOf:
          - type: string
            format: binary
            contentMediaType: application/octet-stream
          - type: 'null'
          title: Priors
          description: cameras.json with pose priors, by file name.
        targets:
          anyOf:
          - type: string
            format: binary
            contentMediaType: application/octet-stream
          - type: 'null'
          title: Targets
          description: cameras.json of extra cameras (no photo) in the site's frame;
            the change masks at each are drawn too (the result's `targets`).
        webhook_url:
          anyOf:
          - type: string
          - type: 'null'
          title: Webhook Url
          description: URL called (POST, JSON) once when the job ends; retried with
            back-off.
      type: object
      required:
      - images
      title: Body_upload_batch_v1_sites__site__batches_post
    ChangePublic:
      properties:
        version:
          type: integer
          title: Version
        job:
          type: string
          title: Job
        id:
          type: integer
          title: Id
        label:
          type: string
          title: Label
        box_min:
          items:
            type: number
          type: array
          title: Box Min
        box_max:
          items:
            type: number
          type: array
          title: Box Max
        views:
          items:
            type: string
          type: array
          title: Views
      type: object
      required:
      - version
      - job
      - id
      - label
      - box_min
      - box_max
      - views
      title: ChangePublic
      description: A change object found by a batch job, with the version that job
        committed.
    Health:
      properties:
        status:
          type: string
          title: Status
        checks:
          additionalProperties:
            type: string
          type: object
          title: Checks
          default: {}
      type: object
      required:
      - status
      title: Health
    JobPublic:
      properties:
        id:
          type: string
          title: Id
        site:
          type: string
          title: Site
        kind:
          type: string
          title: Kind
        state:
          type: string
          enum:
          - queued
          - running
          - succeeded
          - failed
          - cancelled
          title: State
        stage:
          type: string
          title: Stage
        progress:
          type: number
          title: Progress
        attempts:
          type: integer
          title: Attempts
        error:
          anyOf:
          - type: string
          - type: 'null'
          title: Error
        error_type:
          anyOf:
          - type: string
          - type: 'null'
          title: Error Type
        created_at:
          type: string
          format: date-time
          title: Created At
        started_at:
          anyOf:
          - type: string
            format: date-time
          - type: 'null'
          title: Started At
        finished_at:
          anyOf:
          - type: string
            format: date-time
          - type: 'null'
          title: Finished At
        base_version:
          anyOf:
          - type: integer
          - type: 'null'
          title: Base Version
        result_version:
          anyOf:
          - type: integer
          - type: 'null'
          title: Result Version
        cancel_requested:
          type: boolean
          title: Cancel Requested
        webhook:
          anyOf:
          - type: string
          - type: 'null'
          title: Webhook
          description: 'Delivery state of the webhook: sending, delivered or failed.'
        stage_seconds:
          additionalProperties:
            type: number
          type: object
          title: Stage Seconds
        summary:
          additionalProperties: true
          type: object
          title: Summary
        links:
          additionalProperties:
            type: string
          type: object
          title: Links
      type: object
      required:
      - id
      - site
      - kind
      - state
      - stage
      - progress
      - attempts
      - error
      - error_type
      - created_at
      - started_at
      - finished_at
      - base_version
      - result_version
      - cancel_requested
      - webhook
      - stage_seconds
      - summary
      - links
      title: JobPublic
    KeyCreate:
      properties:
        site:
          type: string
          pattern: ^[a-z0-9][a-z0-9_-]{0,62}$
          title: Site
        scope:
          type: string
          enum:
          - read
          - write
          title: Scope
          default: read
        name:
          type: string
          maxLength: 200
          pattern: ^[^\x00]*$
          title: Name
          default: ''
      type: object
      required:
      - site
      title: KeyCreate
    KeyCreated:
      properties:
        id:
          type: integer
          title: Id
        prefix:
          type: string
          title: Prefix
        site:
          type: string
          title: Site
        scope:
          type: string
          title: Scope
        name:
          type: string
          title: Name
        created_at:
          type: string
          format: date-time
          title: Created At
        revoked:
          type: boolean
          title: Revoked
        key:
          type: string
          title: Key
          description: The secret; shown once, store it now.
      type: object
      required:
      - id
      - prefix
      - site
      - scope
      - name
      - created_at
      - revoked
      - key
      title: KeyCreated
    KeyPublic:
      properties:
        id:
          type: integer
          title: Id
        prefix:
          type: string
          title: Prefix
        site:
          type: string
          title: Site
        scope:
          type: string
          title: Scope
        name:
          type: string
          title: Name
        created_at:
          type: string
          format: date-time
          title: Created At
        revoked:
          type: boolean
          title: Revoked
      type: object
      required:
      - id
      - prefix
      - site
      - scope
      - name
      - created_at
      - revoked
      title: KeyPublic
    RefitRequest:
      properties:
        iterations:
          anyOf:
          - type: integer
            maximum: 100000.0
            minimum: 1.0
          - type: 'null'
          title: Iterations
          description: 'Optimisation steps (default: the service''s RefitConfig.train.iterations).'
        webhook_url:
          anyOf:
          - type: string
            maxLength: 2000
          - type: 'null'
          title: Webhook Url
          description: POSTed the job when it ends.
      additionalProperties: false
      type: object
      title: RefitRequest
      description: A full re-fit of the site's 3DGS from all its current photos.
    Retention:
      properties:
        keep_last:
          anyOf:
          - type: integer
            minimum: 0.0
          - type: 'null'
          title: Keep Last
          description: The newest versions kept.
        daily_days:
          anyOf:
          - type: integer
            minimum: 0.0
          - type: 'null'
          title: Daily Days
          description: Newest version of each day, this many days back.
        weekly_weeks:
          anyOf:
          - type: integer
            minimum: 0.0
          - type: 'null'
          title: Weekly Weeks
          description: Newest of each ISO week, this many weeks back.
        monthly_months:
          anyOf:
          - type: integer
            minimum: 0.0
          - type: 'null'
          title: Monthly Months
          description: Newest of each month, this many months back.
      type: object
      title: Retention
      description: A site's retention policy; a field left out takes the policy's
        default (service/gc.py).
    SiteCreate:
      properties:
        name:
          type: string
          pattern: ^[a-z0-9][a-z0-9_-]{0,62}$
          title: Name
          description: Lower-case letters, digits, '-' and '_'; used in URLs.
        description:
          type: string
          maxLength: 2000
          pattern: ^[^\x00]*$
          title: Description
          default: ''
      type: object
      required:
      - name
      title: SiteCreate
    SitePublic:
      properties:
        name:
          type: string
          title: Name
        description:
          type: string
          title: Description
        created_at:
          type: string
          format: date-time
          title: Created At
        latest_version:
          anyOf:
          - type: integer
          - type: 'null'
          title: Latest Version
        versions:
          type: integer
          title: Versions
        retention:
          anyOf:
          - additionalProperties:
              type: integer
            type: object
          - type: 'null'
          title: Retention
          description: 'The site''s own retention policy; null: the server''s (SCAR3D_RETENTION).'
        links:
          additionalProperties:
            type: string
          type: object
          title: Links
      type: object
      required:
      - name
      - description
      - created_at
      - latest_version
      - versions
      - links
      title: SitePublic
    VersionPublic:
      properties:
        site:
          type: string
          title: Site
        number:
          type: integer
          title: Number
        parent:
          anyOf:
          - type: integer
          - type: 'null'
          title: Parent
        state:
          type: string
          title: State
        created_at:
          type: string
          format: date-time
          title: Created At
        gaussians:
          type: integer
          title: Gaussians
        cameras:
          type: integer
          title: Cameras
        images:
          type: integer
          title: Images
        job:
          anyOf:
          - type: string
          - type: 'null'
          title: Job
        pinned:
          type: boolean
          title: Pinned
          description: Kept by every retention policy until unpinned.
          default: false
        stored_bytes:
          anyOf:
          - type: integer
          - type: 'null'
          title: Stored Bytes
          description: Bytes this version added to storage (chunks its parent did
            not have).
        links:
          additionalProperties:
            type: string
          type: object
          title: Links
      type: object
      required:
      - site
      - number
      - parent
      - state
      - created_at
      - gaussians
      - cameras
      - images
      - job
      - links
      title: VersionPublic
    Problem:
      description: RFC 9457 problem details (media type application/problem+json).
      properties:
        type:
          description: 'Stable identifier of the kind of error: urn:scar3d:problem:<name>.'
          title: Type
          type: string
        title:
          title: Title
          type: string
        status:
          title: Status
          type: integer
        detail:
          description: What went wrong and what to do about it.
          title: Detail
          type: string
        instance:
          anyOf:
          - type: string
          - type: 'null'
          default: null
          title: Instance
        file:
          anyOf:
          - type: string
          - type: 'null'
          default: null
          description: The uploaded file or form field at fault.
          title: File
        errors:
          anyOf:
          - items:
              additionalProperties: true
              type: object
            type: array
          - type: 'null'
          default: null
          description: Field errors of a validation-error.
          title: Errors
      required:
      - type
      - title
      - status
      - detail
      title: Problem
      type: object
